//! The Python client's own tests (clients/python, pytest) against this
//! build's `homogenizer` binary: each test starts `homogenizer serve` on
//! loopback. Skipped, with the reason on stderr, where httpx or pytest is
//! missing, unless HOMOGENIZER_REQUIRE_PYTHON=1 (as in CI, which installs
//! them, meshio and the package).

use std::process::Command;

/// `Err(why)` when python3 cannot import one of `modules`.
fn python_has(modules: &[&str]) -> Result<(), String> {
    let code = format!("import {}", modules.join(", "));
    match Command::new("python3").args(["-c", &code]).output() {
        Err(e) => Err(format!("no python3 ({e})")),
        Ok(out) if !out.status.success() => Err(format!(
            "python3 cannot `{code}`: {}",
            String::from_utf8_lossy(&out.stderr).lines().last().unwrap_or("")
        )),
        Ok(_) => Ok(()),
    }
}

#[test]
fn python_client_passes_its_tests_against_the_server() {
    let required = std::env::var("HOMOGENIZER_REQUIRE_PYTHON").is_ok_and(|v| v == "1");
    if let Err(why) = python_has(&["httpx", "pytest"]) {
        assert!(!required, "HOMOGENIZER_REQUIRE_PYTHON=1, but {why}");
        eprintln!("skipped: {why} (pip install httpx pytest meshio ./clients/python)");
        return;
    }
    let out = Command::new("python3")
        .args(["-m", "pytest", "-q", "-p", "no:cacheprovider", "clients/python"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("HOMOGENIZER_BIN", env!("CARGO_BIN_EXE_homogenizer"))
        .env("PYTHONDONTWRITEBYTECODE", "1")
        .output()
        .expect("python3 runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "pytest clients/python failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // pytest's summary ("N passed in S s"), shown with --nocapture
    println!("{}", stdout.lines().last().unwrap_or(""));
}
