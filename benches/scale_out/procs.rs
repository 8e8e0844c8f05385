//! The processes under test: `homogenizer serve --role api` and
//! `homogenizer worker`, started from the benchmark's build and stopped on
//! drop.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_homogenizer");

/// `homogenizer` without our environment's `HOMOGENIZER_*` settings (a
/// token, a database, a log format): the benchmark sets what it measures.
fn homogenizer() -> Command {
    let mut c = Command::new(BIN);
    for (k, _) in std::env::vars_os() {
        if k.to_string_lossy().starts_with("HOMOGENIZER_") {
            c.env_remove(k);
        }
    }
    c
}

/// A child process, stopped (SIGTERM, then SIGKILL) on drop.
pub struct Proc {
    pub child: Child,
    pub what: String,
}

impl Proc {
    pub fn alive(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(None))
    }

    pub fn stop(&mut self) {
        if !self.alive() {
            return;
        }
        let _ = Command::new("kill")
            .args(["-TERM", &self.child.id().to_string()])
            .status();
        let deadline = Instant::now() + Duration::from_secs(10);
        while self.alive() && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(20));
        }
        if self.alive() {
            eprintln!("warning: {} ignored SIGTERM; killed", self.what);
            let _ = self.child.kill();
        }
        let _ = self.child.wait();
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        self.stop();
    }
}

/// The first line the child prints on its stdout (where it says it is up).
fn first_line(child: &mut Child) -> String {
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    line
}

/// Forwards a child's warnings and errors to our stderr; sends once on
/// `ready` when a line contains `marker`.
fn drain(
    stream: impl std::io::Read + Send + 'static,
    tag: String,
    marker: &'static str,
    ready: std::sync::mpsc::Sender<()>,
) {
    std::thread::spawn(move || {
        let mut sent = false;
        for line in BufReader::new(stream).lines() {
            let Ok(line) = line else { break };
            if !sent && line.contains(marker) {
                let _ = ready.send(());
                sent = true;
            }
            if line.contains("WARN") || line.contains("ERROR") {
                eprintln!("[{tag}] {line}");
            }
        }
    });
}

pub fn start_api(database: &str, capacity: usize) -> (Proc, String) {
    let mut child = homogenizer()
        .args([
            "serve",
            "--role",
            "api",
            "--bind",
            "127.0.0.1:0",
            "--database",
            database,
        ])
        .args(["--queue-capacity", &capacity.to_string(), "--grace-period", "5"])
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("start homogenizer serve");
    let line = first_line(&mut child);
    let base = line
        .trim()
        .strip_prefix("listening on ")
        .unwrap_or_else(|| panic!("serve: unexpected first line {line:?}"))
        .to_string();
    let c = homogenizer::service::client::blocking().build().unwrap();
    let deadline = Instant::now() + Duration::from_secs(30);
    while !c.get(format!("{base}/readyz")).send().is_ok_and(|r| r.status() == 200) {
        assert!(Instant::now() < deadline, "the API at {base} never became ready");
        std::thread::sleep(Duration::from_millis(20));
    }
    (
        Proc {
            child,
            what: "serve --role api".into(),
        },
        base,
    )
}

/// `homogenizer worker` with one worker of one thread; returns once it
/// logged "worker started" (connected, migrated, polling).
pub fn start_worker(database: &str, index: usize, cache: &str) -> Proc {
    let mut child = homogenizer()
        .args(["worker", "--database", database, "--workers", "1", "--threads", "1"])
        .args([
            "--cache",
            cache,
            "--node-name",
            &format!("bench{index}"),
            "--grace-period",
            "5",
        ])
        .env("RUST_LOG", "warn,homogenizer::service::worker=info")
        .env("NO_COLOR", "1")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start homogenizer worker");
    let line = first_line(&mut child);
    assert!(line.starts_with("worker on "), "worker: unexpected first line {line:?}");
    let (tx, rx) = std::sync::mpsc::channel();
    drain(
        child.stderr.take().unwrap(),
        format!("worker {index}"),
        "worker started",
        tx,
    );
    rx.recv_timeout(Duration::from_secs(30))
        .expect("the worker never logged 'worker started'");
    Proc {
        child,
        what: format!("worker {index}"),
    }
}
