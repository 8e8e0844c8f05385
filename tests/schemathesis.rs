//! openapi.yaml and the server agree: schemathesis (`st run --checks all`,
//! a fixed seed, stateful links create -> get -> result -> delete) against a
//! real `homogenizer serve` with a token. Skipped (with a note) when `st` is
//! not installed, unless HOMOGENIZER_REQUIRE_SCHEMATHESIS=1 (CI installs it).

mod service_common;

use std::process::Command;

use service_common::*;

#[test]
fn schemathesis_finds_no_failure() {
    let st = Command::new("st").arg("--version").output();
    if !st.as_ref().is_ok_and(|o| o.status.success()) {
        assert!(
            std::env::var("HOMOGENIZER_REQUIRE_SCHEMATHESIS").as_deref() != Ok("1"),
            "HOMOGENIZER_REQUIRE_SCHEMATHESIS=1 but `st` (schemathesis) does not run: {st:?}"
        );
        eprintln!("note: schemathesis (`st`) is not installed; skipped (pip install schemathesis)");
        return;
    }
    let dir = TempDir::new("schemathesis");
    let database = fresh_database(Backend::Sqlite, dir.path());
    let server = Process::start(
        &database,
        &["--api-token", "tok", "--max-elements", "20000", "--threads", "2"],
    );
    let root = env!("CARGO_MANIFEST_DIR");
    let run = || {
        let out = Command::new("st")
            .current_dir(root)
            .args(["--config-file", "schemathesis.toml", "--no-color"])
            .args(["run", "openapi.yaml", "--url", &server.base])
            // use_after_free: DELETE cancels; the cancelled job stays readable (schemathesis.toml)
            .args(["--checks", "all", "--exclude-checks", "use_after_free"])
            .args(["--seed", "14", "--max-examples", "25"])
            .args(["--header", "Authorization: Bearer tok", "--workers", "2"])
            .args(["--request-timeout", "30"])
            .output()
            .unwrap();
        let text = format!(
            "{}\n{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        (out, text)
    };
    let (mut out, mut text) = run();
    // An error inside schemathesis itself, no check failed: seen once in
    // three runs on 2026-12-25 (hypothesis' lambda-source cache under two
    // workers: "AST constructor recursion depth mismatch", every test case
    // passed), and the next run passed; on 2026-12-25 at 14:15 it came twice
    // in a row in a clean-clone CI run. Up to three retries for that alone;
    // a failed check (a FAILURES section) is never retried.
    for _ in 0..3 {
        if out.status.success() || !text.contains("Runtime Error") || text.contains("FAILURES") {
            break;
        }
        eprintln!("note: schemathesis stopped on an error of its own (no check failed); running it again");
        (out, text) = run();
    }
    let tail: String = text
        .lines()
        .rev()
        .take(25)
        .collect::<Vec<_>>()
        .into_iter()
        .rev()
        .collect::<Vec<_>>()
        .join("\n");
    eprintln!("{tail}");
    assert!(out.status.success(), "schemathesis found failures:\n{text}");
}
