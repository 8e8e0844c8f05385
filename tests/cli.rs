//! The command line end to end: exit statuses, error output, file formats.

use std::path::PathBuf;
use std::process::Command;

use homogenizer::scenes::Scene;
use serde_json::Value;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_homogenizer"))
}

fn temp_path(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("homogenizer-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// A small job in a file of its own per call: the tests run in parallel,
/// and one rewriting a shared file (truncated, then written) while another
/// command reads it gave that one an empty job ("EOF while parsing").
fn small_job() -> PathBuf {
    use std::sync::atomic::{AtomicUsize, Ordering};
    static CALLS: AtomicUsize = AtomicUsize::new(0);
    let path = temp_path(&format!("small-{}.json", CALLS.fetch_add(1, Ordering::Relaxed)));
    let mut job = Scene::BarSwing.job_with_fine_cells([2, 2, 6]);
    job.method.modes = 4;
    std::fs::write(&path, serde_json::to_string(&job).unwrap()).unwrap();
    path
}

#[test]
fn example_prints_a_job_that_check_accepts() {
    let out = bin().args(["example", "bar-twist"]).output().unwrap();
    assert!(out.status.success());
    let path = temp_path("twist.json");
    std::fs::write(&path, &out.stdout).unwrap();
    let check = bin().arg("check").arg(&path).output().unwrap();
    assert_eq!(
        check.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&check.stderr)
    );
    let text = String::from_utf8_lossy(&check.stdout);
    assert!(text.contains("13056 tets") && text.contains("2835 vertices"), "{text}");
}

#[test]
fn invalid_jobs_exit_2_with_every_error_on_stderr() {
    let path = temp_path("bad.json");
    let mut job: Value = serde_json::to_value(Scene::BarSag.job_with_fine_cells([1, 1, 2])).unwrap();
    job["fine_mesh"]["materials"][1]["poisson_ratio"] = 0.5.into();
    job["fine_mesh"]["tets"][3][0] = 999.into();
    std::fs::write(&path, job.to_string()).unwrap();
    for cmd in ["check", "modes"] {
        let out = bin().arg(cmd).arg(&path).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "{cmd}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains("fine_mesh.materials[1].poisson_ratio") && err.contains("fine_mesh.tets[3][0]"),
            "{err}"
        );
    }
    std::fs::write(&path, "{\"fine_mesh\": ").unwrap();
    let out = bin().arg("check").arg(&path).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("line 1, column"));
}

/// `--out` a named pipe (as `/dev/null` or `/dev/stdout` would be): the
/// output goes through it, and the pipe is still a pipe afterwards (a
/// rename from a temporary file would have replaced it with a file).
#[test]
fn out_to_a_non_regular_file_writes_through_it() {
    use std::os::unix::fs::FileTypeExt;
    let fifo = temp_path("out.fifo");
    let _ = std::fs::remove_file(&fifo);
    let made = Command::new("mkfifo").arg(&fifo).status().expect("mkfifo runs");
    assert!(made.success());
    let reader = {
        let fifo = fifo.clone();
        std::thread::spawn(move || std::fs::read_to_string(&fifo).expect("read the pipe"))
    };
    let out = bin()
        .arg("modes")
        .arg(small_job())
        .arg("--out")
        .arg(&fifo)
        .arg("--quiet")
        .output()
        .unwrap();
    if !out.status.success() {
        // the reader waits for a writer: give it one, so the test fails
        // instead of hanging
        let _ = std::fs::write(&fifo, "");
        panic!("{}", String::from_utf8_lossy(&out.stderr));
    }
    // first the pipe itself: had it been replaced, the reader would wait
    // on it for ever
    let kind = std::fs::symlink_metadata(&fifo).unwrap().file_type();
    assert!(kind.is_fifo(), "the pipe was replaced: {kind:?}");
    let text = reader.join().expect("reader");
    let basis: Value = serde_json::from_str(&text).expect("the basis JSON came through the pipe");
    assert_eq!(basis["eigenvalues"].as_array().map(Vec::len), Some(4));
    assert!(!fifo.with_extension("tmp").exists());
    std::fs::remove_file(&fifo).unwrap();
}

#[test]
fn modes_writes_the_basis_file() {
    let out_path = temp_path("basis.json");
    let out = bin()
        .arg("modes")
        .arg(small_job())
        .arg("--out")
        .arg(&out_path)
        .arg("--quiet")
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let basis: Value = serde_json::from_str(&std::fs::read_to_string(&out_path).unwrap()).unwrap();
    let eig: Vec<f64> = serde_json::from_value(basis["eigenvalues"].clone()).unwrap();
    let freq: Vec<f64> = serde_json::from_value(basis["frequencies_hz"].clone()).unwrap();
    assert_eq!(eig.len(), 4);
    for (l, f) in eig.iter().zip(&freq) {
        assert!((f - l.sqrt() / (2.0 * std::f64::consts::PI)).abs() <= 1e-12 * f);
    }
    assert!(eig.windows(2).all(|w| w[0] <= w[1]));
    let n_dofs = 3 * 3 * 3 * 7;
    let modes = basis["modes"].as_array().unwrap();
    assert_eq!(modes.len(), 4);
    // the top layer (z = 0.34, vertex layer k = 6) is fixed: zeros there
    for m in modes {
        let m: Vec<f64> = serde_json::from_value(m.clone()).unwrap();
        assert_eq!(m.len(), n_dofs);
        assert!(m[3 * 9 * 6..].iter().all(|&x| x == 0.0));
        assert!(m[..3 * 9 * 6].iter().any(|&x| x != 0.0));
    }
    let derivs = basis["modal_derivatives"].as_array().unwrap();
    assert_eq!(derivs.len(), 10, "4 modes give 10 pairs j <= k");
    for d in derivs {
        let pair: [usize; 2] = serde_json::from_value(d["pair"].clone()).unwrap();
        assert!(pair[0] <= pair[1]);
        assert_eq!(d["vector"].as_array().unwrap().len(), n_dofs);
    }
    let residuals: Vec<f64> = serde_json::from_value(basis["diagnostics"]["eigen_residuals"].clone()).unwrap();
    assert!(residuals.iter().all(|&r| r <= 1e-8));
}

#[test]
fn run_writes_a_complete_result() {
    let out_path = temp_path("result.json");
    let cache = temp_path("cache");
    let run = |quiet: bool| {
        let mut cmd = bin();
        cmd.arg("run")
            .arg(small_job())
            .arg("--out")
            .arg(&out_path)
            .arg("--cache")
            .arg(&cache);
        if quiet {
            cmd.arg("--quiet");
        }
        cmd.output().unwrap()
    };
    let out = run(true);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let result: Value = serde_json::from_str(&std::fs::read_to_string(&out_path).unwrap()).unwrap();
    for key in [
        "coarse_mesh",
        "elements",
        "modes",
        "timings_s",
        "warnings",
        "diagnostics",
    ] {
        assert!(result.get(key).is_some(), "result lacks {key}");
    }
    let elements = result["elements"].as_array().unwrap();
    assert_eq!(elements.len(), 702, "bar scenes use the 3x3x13 coarse grid");
    assert_eq!(result["coarse_mesh"]["tets"].as_array().unwrap().len(), 702);
    for e in elements {
        assert_eq!(e["elasticity"].as_array().unwrap().len(), 6);
        assert!(e["density"].as_f64().unwrap() > 0.0);
        assert!(e["fit"]["min_eigenvalue"].as_f64().unwrap() > 0.0);
    }
    for key in ["fem", "modes", "derivatives", "transfer", "overlaps", "fit", "total"] {
        assert!(result["timings_s"][key].as_f64().is_some(), "timings lack {key}");
    }
    assert_eq!(result["diagnostics"]["cache_hit"], Value::Bool(false));
    // the second run reuses the fine stages and says so on stderr
    let out = run(false);
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("fine stages from the cache"));
    let again: Value = serde_json::from_str(&std::fs::read_to_string(&out_path).unwrap()).unwrap();
    assert_eq!(again["diagnostics"]["cache_hit"], Value::Bool(true));
    assert_eq!(again["elements"], result["elements"]);
}

#[test]
fn migrate_applies_the_migrations_of_a_database_named_in_a_file() {
    let db = temp_path("migrated.db");
    let _ = std::fs::remove_file(&db);
    let url_file = temp_path("database_url");
    // surrounding whitespace, as `echo url > file` leaves it
    std::fs::write(&url_file, format!("  {}\n", db.display())).unwrap();
    let out = bin()
        .arg("migrate")
        .arg("--database-file")
        .arg(&url_file)
        .env_remove("HOMOGENIZER_DATABASE")
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).starts_with("migrated "));
    let applied: i64 = tokio::runtime::Runtime::new().unwrap().block_on(async {
        let url = format!("sqlite://{}", db.display());
        let mut conn = <sqlx::SqliteConnection as sqlx::Connection>::connect(&url)
            .await
            .unwrap();
        sqlx::query_scalar("SELECT count(*) FROM _sqlx_migrations WHERE success")
            .fetch_one(&mut conn)
            .await
            .unwrap()
    });
    let files = std::fs::read_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/migrations/sqlite"))
        .unwrap()
        .filter(|e| e.as_ref().unwrap().path().extension().is_some_and(|x| x == "sql"))
        .count();
    assert_eq!(applied as usize, files, "every migration applied");

    // an empty file, and a URL given twice, are input errors naming the problem
    std::fs::write(&url_file, "\n").unwrap();
    let out = bin()
        .arg("migrate")
        .arg("--database-file")
        .arg(&url_file)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("the file is empty"));
    let out = bin()
        .args(["migrate", "--database", "x.db", "--database-file"])
        .arg(&url_file)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("cannot be used with"));
}
