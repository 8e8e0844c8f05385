//! The deployment files (Dockerfile, docker-compose.yml, deploy/k8s/)
//! checked without a container engine or a cluster: hadolint, the Compose
//! Specification's schema, Kubernetes' API schemas at pinned versions, and
//! deploy/check.py (that they fit this build's binary and each other).
//! The tools are Python packages; each test is skipped, with the reason on
//! stderr, where its tool is missing, unless HOMOGENIZER_REQUIRE_PYTHON=1
//! (as in CI, whose .ci/run installs them at pinned versions).

use std::path::Path;
use std::process::Command;

/// Kubernetes versions the manifests are validated against (kubernetes-validate's schemas).
const KUBERNETES_VERSIONS: [&str; 2] = ["1.33.0", "1.37.0"];

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// Runs `program args` in the repository root and asserts it succeeds;
/// `None` (a skip) when the program is missing and not required.
fn run(program: &str, args: &[&str]) -> Option<String> {
    let required = std::env::var("HOMOGENIZER_REQUIRE_PYTHON").is_ok_and(|v| v == "1");
    let out = match Command::new(program).args(args).current_dir(root()).output() {
        Ok(out) => out,
        Err(e) => {
            assert!(!required, "HOMOGENIZER_REQUIRE_PYTHON=1, but {program} cannot run: {e}");
            eprintln!("skipped: no {program} ({e})");
            return None;
        }
    };
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    if !required && text.contains("No module named") {
        eprintln!("skipped: {program}: {}", text.lines().last().unwrap_or(""));
        return None;
    }
    assert!(out.status.success(), "{program} {args:?} failed:\n{text}");
    Some(text)
}

#[test]
fn dockerfile_passes_hadolint() {
    run("hadolint", &["Dockerfile"]);
}

#[test]
fn compose_file_follows_the_compose_specification() {
    run(
        "check-jsonschema",
        &["--builtin-schema", "vendor.compose-spec", "docker-compose.yml"],
    );
}

#[test]
fn kubernetes_manifests_validate_against_pinned_versions() {
    let mut files: Vec<String> = std::fs::read_dir(root().join("deploy/k8s"))
        .expect("deploy/k8s")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|x| x == "yaml") && !p.ends_with("kustomization.yaml"))
        .map(|p| p.strip_prefix(root()).expect("inside").display().to_string())
        .collect();
    files.sort();
    assert!(files.len() >= 5, "the manifests: {files:?}");
    for version in KUBERNETES_VERSIONS {
        let mut args = vec!["--strict", "-k", version];
        args.extend(files.iter().map(String::as_str));
        let Some(out) = run("kubernetes-validate", &args) else {
            return;
        };
        // one `passed` line per resource: none was skipped as unknown
        let resources: usize = files
            .iter()
            .map(|f| {
                let text = std::fs::read_to_string(root().join(f)).expect("manifest");
                text.lines().filter(|l| l.starts_with("kind:")).count()
            })
            .sum();
        assert_eq!(out.matches(" passed ").count(), resources, "{out}");
    }
}

#[test]
fn deploy_files_fit_the_binary_and_each_other() {
    run("python3", &["deploy/check.py", env!("CARGO_BIN_EXE_homogenizer")]);
}
