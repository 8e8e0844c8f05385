//! Helpers of the service tests: fresh databases of either backend, an
//! in-process server on port 0, server and worker subprocesses, small jobs,
//! and validation against openapi.yaml.
//!
//! PostgreSQL: the server named by `HOMOGENIZER_TEST_POSTGRES` (a URL;
//! `.ci/postgres` starts one), each test on a database of its own. Without
//! it the PostgreSQL tests say they were skipped, unless
//! `HOMOGENIZER_REQUIRE_POSTGRES=1` (CI) makes that a failure.
#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use homogenizer::scenes::Scene;
use homogenizer::service::{self, ServeConfig};
use reqwest::blocking::{Client, Response};
use serde_json::Value;

/// A scratch directory removed on drop.
pub struct TempDir(pub PathBuf);

impl TempDir {
    pub fn new(tag: &str) -> Self {
        static N: AtomicUsize = AtomicUsize::new(0);
        let dir = std::env::temp_dir().join(format!(
            "homogenizer-{tag}-{}-{}",
            std::process::id(),
            N.fetch_add(1, Ordering::SeqCst)
        ));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Self(dir)
    }
    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// `[2,2,6]` bar-swing with 4 modes and at most 10 correction iterations:
/// well under a second (the default cap of 100 lets this one run 54
/// iterations, 2.9 s of a 3.1 s job, which thirty jobs of scale_out under
/// load cannot afford).
pub fn small_job() -> Value {
    let mut job = Scene::BarSwing.job_with_fine_cells([2, 2, 6]);
    job.method.modes = 4;
    job.method.correction = Some(homogenizer::job::CorrectionSpec {
        max_iterations: 10,
        ..Default::default()
    });
    serde_json::to_value(job).unwrap()
}

/// A job that runs for a second or more.
pub fn slow_job() -> Value {
    serde_json::to_value(Scene::BarSwing.job_with_fine_cells([8, 8, 34])).unwrap()
}

pub fn client() -> Client {
    service::client::blocking()
        .timeout(Duration::from_secs(60))
        .build()
        .unwrap()
}

pub use homogenizer::service::store::Backend;

/// The test PostgreSQL server's URL; `None` (with a note on stderr) when
/// none is configured and none is required.
pub fn postgres_server() -> Option<String> {
    match std::env::var("HOMOGENIZER_TEST_POSTGRES") {
        Ok(url) if !url.is_empty() => Some(url),
        _ => {
            assert!(
                std::env::var("HOMOGENIZER_REQUIRE_POSTGRES").as_deref() != Ok("1"),
                "HOMOGENIZER_REQUIRE_POSTGRES=1 but HOMOGENIZER_TEST_POSTGRES is not set (start one: .ci/postgres)"
            );
            eprintln!("skipped: no PostgreSQL (set HOMOGENIZER_TEST_POSTGRES=$(.ci/postgres) to run this test)");
            None
        }
    }
}

/// A fresh, empty database: a SQLite file in `dir`, or a new database on
/// the test PostgreSQL server.
pub fn fresh_database(backend: Backend, dir: &Path) -> String {
    match backend {
        Backend::Sqlite => dir.join("jobs.db").to_string_lossy().into_owned(),
        Backend::Postgres => {
            let server = postgres_server().expect("the caller checked postgres_server()");
            static N: AtomicUsize = AtomicUsize::new(0);
            let name = format!(
                "hz_{}_{}_{}",
                std::process::id(),
                N.fetch_add(1, Ordering::SeqCst),
                uuid::Uuid::new_v4().simple().to_string().get(..8).unwrap()
            );
            let mut url = url::Url::parse(&server).unwrap();
            url.set_path(&format!("/{name}"));
            let url = url.to_string();
            create_database(&url);
            url
        }
    }
}

/// Runs `test` on SQLite and on PostgreSQL: `both_backends!(name, ...)`
/// makes `sqlite::name` and `postgres::name` tests of `fn name(Backend)`.
#[macro_export]
macro_rules! both_backends {
    ($($name:ident),* $(,)?) => {
        mod sqlite {
            $( #[test] fn $name() { super::$name(super::Backend::Sqlite) } )*
        }
        mod postgres {
            $( #[test] fn $name() {
                if super::postgres_server().is_some() {
                    super::$name(super::Backend::Postgres)
                }
            } )*
        }
    };
}

/// Runs `sql` statements on `database` (a SQLite path or a PostgreSQL URL)
/// over a connection of its own, beside any server using it.
pub fn execute_sql(database: &str, statements: &[&'static str]) {
    use sqlx::{Connection, Executor};
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    runtime.block_on(async {
        if Backend::of(database) == Backend::Postgres {
            let mut conn = sqlx::PgConnection::connect(database).await.unwrap();
            for sql in statements {
                conn.execute(*sql).await.unwrap();
            }
        } else {
            let options = sqlx::sqlite::SqliteConnectOptions::new().filename(database);
            let mut conn = sqlx::SqliteConnection::connect_with(&options).await.unwrap();
            for sql in statements {
                conn.execute(*sql).await.unwrap();
            }
        }
    });
}

/// A server in this process, on its own runtime thread.
pub struct Server {
    pub base: String,
    pub dir: TempDir,
    pub database: String,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<anyhow::Result<()>>>,
}

impl Server {
    pub fn start(backend: Backend, configure: impl FnOnce(&mut ServeConfig)) -> Self {
        let dir = TempDir::new("service");
        let database = fresh_database(backend, dir.path());
        Self::start_on(dir, &database, configure)
    }

    /// A server on an existing database (another node of the same service).
    pub fn start_on(dir: TempDir, database: &str, configure: impl FnOnce(&mut ServeConfig)) -> Self {
        let mut config = ServeConfig::with_database(database);
        config.grace_period = 10.0;
        config.progress_interval_ms = 50;
        configure(&mut config);
        let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        listener.set_nonblocking(true).unwrap();
        let base = format!("http://{}", listener.local_addr().unwrap());
        let (tx, rx) = tokio::sync::oneshot::channel::<()>();
        let thread = std::thread::spawn(move || {
            let runtime = tokio::runtime::Builder::new_multi_thread()
                .worker_threads(2)
                .enable_all()
                .build()?;
            runtime.block_on(async move {
                let listener = tokio::net::TcpListener::from_std(listener)?;
                service::serve(listener, config, async move {
                    let _ = rx.await;
                })
                .await
            })
        });
        let server = Server {
            base,
            dir,
            database: database.to_string(),
            stop: Some(tx),
            thread: Some(thread),
        };
        wait_ready(&server.base);
        server
    }

    pub fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    /// Graceful stop; returns serve's outcome.
    pub fn stop(mut self) -> anyhow::Result<()> {
        self.stop.take().map(|tx| tx.send(()));
        self.thread.take().unwrap().join().unwrap()
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
            if let Some(t) = self.thread.take() {
                let _ = t.join();
            }
        }
    }
}

pub fn wait_ready(base: &str) {
    let c = client();
    let deadline = Instant::now() + Duration::from_secs(30);
    while Instant::now() < deadline {
        if c.get(format!("{base}/readyz")).send().is_ok_and(|r| r.status() == 200) {
            return;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    panic!("server at {base} never became ready");
}

/// `homogenizer serve` (or `homogenizer worker`) as a subprocess (for
/// kill -9, SIGTERM and several nodes); `base` is empty for a worker.
pub struct Process {
    pub child: Child,
    pub base: String,
}

/// `homogenizer <args>` with stdout piped (stderr inherited), and its stdout.
fn spawn(command: &mut Command) -> (Child, BufReader<std::process::ChildStdout>) {
    let mut child = command
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let stdout = BufReader::new(child.stdout.take().unwrap());
    (child, stdout)
}

/// The next stdout line, `listening on <base>`: the base URL, once ready.
fn listening(stdout: &mut BufReader<std::process::ChildStdout>) -> String {
    let mut line = String::new();
    stdout.read_line(&mut line).unwrap();
    let base = line
        .trim()
        .strip_prefix("listening on ")
        .unwrap_or_else(|| panic!("unexpected line {line:?}"))
        .to_string();
    wait_ready(&base);
    base
}

impl Process {
    pub fn start(database: &str, extra: &[&str]) -> Self {
        Self::start_at("127.0.0.1:0", database, extra)
    }

    /// `start` on a given address (e.g. the one a killed server had).
    pub fn start_at(bind: &str, database: &str, extra: &[&str]) -> Self {
        let (child, mut stdout) = spawn(
            Command::new(env!("CARGO_BIN_EXE_homogenizer"))
                .args(["serve", "--bind", bind, "--database", database])
                .args(["--progress-interval-ms", "50"])
                .args(extra),
        );
        let base = listening(&mut stdout);
        Process { child, base }
    }

    /// `homogenizer worker` on `database`, once it has started (progress
    /// and polling every 50 ms unless `extra` sets them).
    pub fn worker(database: &str, extra: &[&str]) -> Self {
        let mut command = Command::new(env!("CARGO_BIN_EXE_homogenizer"));
        command.args(["worker", "--database", database]);
        for flag in ["--progress-interval-ms", "--poll-interval-ms"] {
            if !extra.contains(&flag) {
                command.args([flag, "50"]);
            }
        }
        let (child, mut stdout) = spawn(command.args(extra));
        let mut line = String::new();
        stdout.read_line(&mut line).unwrap();
        assert!(line.starts_with("worker on "), "unexpected first line {line:?}");
        // with --metrics-bind: the second line says where
        let base = if extra.contains(&"--metrics-bind") {
            listening(&mut stdout)
        } else {
            String::new()
        };
        Process { child, base }
    }

    pub fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    pub fn kill9(mut self) {
        self.child.kill().unwrap(); // SIGKILL on unix
        self.child.wait().unwrap();
    }

    /// SIGTERM; returns the exit status's success.
    pub fn terminate(mut self) -> bool {
        let ok = Command::new("kill")
            .args(["-TERM", &self.child.id().to_string()])
            .status()
            .unwrap()
            .success();
        assert!(ok, "kill -TERM failed");
        self.child.wait().unwrap().success()
    }
}

impl Drop for Process {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Creates the (PostgreSQL) database a URL names.
pub fn create_database(url: &str) {
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    runtime.block_on(async {
        use sqlx::migrate::MigrateDatabase;
        sqlx::any::install_default_drivers();
        sqlx::Any::create_database(url).await.unwrap();
    });
}

pub fn post_job(c: &Client, url: &str, job: &Value) -> Response {
    c.post(url).json(job).send().unwrap()
}

pub fn get_json(c: &Client, url: &str) -> Value {
    let r = c.get(url).send().unwrap();
    assert!(r.status().is_success(), "GET {url}: {}", r.status());
    r.json().unwrap()
}

/// Polls a job until its status satisfies `done`.
pub fn wait_for(c: &Client, url: &str, timeout: Duration, done: impl Fn(&Value) -> bool) -> Value {
    let deadline = Instant::now() + timeout;
    loop {
        let job = get_json(c, url);
        if done(&job) {
            return job;
        }
        assert!(Instant::now() < deadline, "timed out waiting on {url}: {job}");
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Posts `job` (202 expected) and polls it until it ends: its id and final
/// view. `url` makes a server's URL from a path.
pub fn submit_and_wait(c: &Client, url: impl Fn(&str) -> String, job: &Value, timeout: Duration) -> (String, Value) {
    let r = post_job(c, &url("/v1/jobs"), job);
    assert_eq!(r.status(), 202);
    let id = r.json::<Value>().unwrap()["id"].as_str().unwrap().to_string();
    let done = wait_for(c, &url(&format!("/v1/jobs/{id}")), timeout, terminal);
    (id, done)
}

pub fn terminal(job: &Value) -> bool {
    matches!(job["status"].as_str(), Some("succeeded" | "failed" | "cancelled"))
}

/// The SSE stream's events as (kind, data).
pub fn sse_events(text: &str) -> Vec<(String, Value)> {
    text.split("\n\n")
        .filter_map(|block| {
            let mut event = None;
            let mut data = String::new();
            for line in block.lines() {
                if let Some(e) = line.strip_prefix("event: ") {
                    event = Some(e.to_string());
                } else if let Some(d) = line.strip_prefix("data: ") {
                    data.push_str(d);
                }
            }
            event.map(|e| (e, serde_json::from_str(&data).unwrap()))
        })
        .collect()
}

/// openapi.yaml as JSON.
pub fn spec() -> Value {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/openapi.yaml")).unwrap();
    serde_norway::from_str(&text).unwrap()
}

/// Validates `value` against `#/components/schemas/<name>` of openapi.yaml.
pub fn assert_schema(name: &str, value: &Value) {
    let mut root = spec();
    root.as_object_mut()
        .unwrap()
        .insert("$ref".into(), Value::String(format!("#/components/schemas/{name}")));
    // keywords of the OpenAPI document itself are not JSON Schema keywords
    for k in ["openapi", "info", "paths", "servers", "security", "tags"] {
        root.as_object_mut().unwrap().remove(k);
    }
    let validator = jsonschema::validator_for(&root).unwrap_or_else(|e| panic!("schema {name}: {e}"));
    let errors: Vec<String> = validator
        .iter_errors(value)
        .map(|e| format!("{} at {}", e, e.instance_path()))
        .collect();
    assert!(
        errors.is_empty(),
        "{name} does not match openapi.yaml: {errors:?}\n{value}"
    );
}

/// A problem+json answer of `status` whose detail or errors mention `needle`.
pub fn assert_problem(r: Response, status: u16, needle: &str) -> Value {
    let got = r.status().as_u16();
    let ct = r
        .headers()
        .get("content-type")
        .map(|v| v.to_str().unwrap().to_string())
        .unwrap_or_default();
    let body: Value = r.json().unwrap_or(Value::Null);
    assert_eq!(got, status, "{body}");
    assert_eq!(ct, "application/problem+json", "{body}");
    assert_schema("Problem", &body);
    assert_eq!(body["status"], status);
    let text = body.to_string();
    assert!(text.contains(needle), "problem does not mention {needle:?}: {body}");
    body
}
