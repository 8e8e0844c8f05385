//! Scale-out benchmark (README.md, "Scale-out"): the job service on PostgreSQL
//! with one API process and 1..n worker processes.
//!
//! (a) end-to-end throughput of small jobs: a fresh database per run, one
//!     `homogenizer serve --role api` process, W `homogenizer worker`
//!     processes (`--workers 1 --threads 1 --cache none` unless `--cache`
//!     says otherwise), N jobs submitted over HTTP; jobs/s from the first
//!     submission to the last `finished_at`, median of the repeats, the
//!     per-job times from the database (pipeline `timings.total`, claim to
//!     finish, between a worker's jobs), the CPU each process used, and the
//!     model min(W / cycle, cores / CPU per job) from the first configuration.
//!     A run during which other processes on the machine used more than
//!     `--max-others` cores is discarded and run again (shared machines).
//! (b) the database's own limit: `Store::claim` + `Store::succeed` on a
//!     queue of 2-byte jobs from 1, 2, 4, 8 concurrent claimers (tokio
//!     tasks sharing one Store, i.e. one pool of 8 connections), on
//!     PostgreSQL and on SQLite, with a 2-byte result and with the small
//!     job's real result (786 kB); plus the latency of a heartbeat, an idle
//!     claim (empty queue) and a reap pass, the other statements a worker runs.
//!
//! ```sh
//! export HOMOGENIZER_TEST_POSTGRES=$(.ci/postgres)
//! cargo bench --bench scale_out -- --jobs 30 --repeats 3
//! ```
//!
//! Arguments (after `--`): `--jobs N` (30), `--repeats N` (3), `--workers 1,2,3`,
//! `--cache none|database|DIR` (none), `--claim-jobs N` (1000),
//! `--claim-jobs-result N` (200; 0: skip), `--claimers 1,2,4,8`,
//! `--only e2e|claims`, `--wait-quiet SECONDS` (0), `--max-others CORES`
//! (0.25), `--retries N` (3). Prints tables and one JSON line starting with
//! `{"bench":"scale_out"`. PostgreSQL's CPU is counted when the server runs
//! on this machine (found by the port of its URL).

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use homogenizer::scenes::Scene;
use homogenizer::service::store::{Insert, Status, Store, now_ms};
use serde_json::{Value, json};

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

struct Args {
    jobs: usize,
    repeats: usize,
    workers: Vec<usize>,
    cache: String,
    claim_jobs: usize,
    claim_jobs_result: usize,
    claimers: Vec<usize>,
    e2e: bool,
    claims: bool,
    /// before each run, wait up to this long for the machine to be idle
    wait_quiet_s: f64,
    /// a run during which other processes used more cores than this is
    /// discarded and run again (at most `retries` extra runs per configuration)
    max_others: f64,
    retries: usize,
}

fn parse_args() -> Args {
    let mut a = Args {
        jobs: 30,
        repeats: 3,
        workers: vec![1, 2, 3],
        cache: "none".into(),
        claim_jobs: 1000,
        claim_jobs_result: 200,
        claimers: vec![1, 2, 4, 8],
        e2e: true,
        claims: true,
        wait_quiet_s: 0.0,
        max_others: 0.25,
        retries: 3,
    };
    let list = |s: &str| -> Vec<usize> {
        s.split(',')
            .map(|x| {
                x.trim()
                    .parse()
                    .unwrap_or_else(|_| usage(&format!("not a number list: {s}")))
            })
            .collect()
    };
    let mut it = std::env::args().skip(1);
    while let Some(arg) = it.next() {
        let mut value = || it.next().unwrap_or_else(|| usage(&format!("{arg} needs a value")));
        match arg.as_str() {
            "--bench" => {} // cargo bench passes it
            "--jobs" => a.jobs = list(&value())[0],
            "--repeats" => a.repeats = list(&value())[0].max(1),
            "--workers" => a.workers = list(&value()),
            "--cache" => a.cache = value(),
            "--claim-jobs" => a.claim_jobs = list(&value())[0],
            "--claim-jobs-result" => a.claim_jobs_result = list(&value())[0],
            "--claimers" => a.claimers = list(&value()),
            "--max-others" => a.max_others = value().parse().unwrap_or_else(|_| usage("--max-others takes cores")),
            "--retries" => a.retries = list(&value())[0],
            "--wait-quiet" => a.wait_quiet_s = value().parse().unwrap_or_else(|_| usage("--wait-quiet takes seconds")),
            "--only" => match value().as_str() {
                "e2e" => a.claims = false,
                "claims" => a.e2e = false,
                other => usage(&format!("--only {other}: expected e2e or claims")),
            },
            other => usage(&format!("unknown argument {other}")),
        }
    }
    a
}

fn usage(msg: &str) -> ! {
    eprintln!(
        "scale_out: {msg}\nusage: cargo bench --bench scale_out -- [--jobs N] [--repeats N] [--workers 1,2,3] \
         [--cache none|database|DIR] [--claim-jobs N] [--claim-jobs-result N] [--claimers 1,2,4,8] [--only e2e|claims] [--wait-quiet SECONDS] [--max-others CORES] [--retries N]"
    );
    std::process::exit(2)
}

/// Nearest-rank quantile of sorted samples.
fn q(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() as f64 - 1.0) * p).round() as usize]
}

fn sorted(mut v: Vec<f64>) -> Vec<f64> {
    v.sort_by(f64::total_cmp);
    v
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

fn dist(v: &[f64]) -> Value {
    let s = sorted(v.to_vec());
    json!({
        "n": s.len(),
        "mean": mean(&s),
        "min": s.first().copied().unwrap_or(f64::NAN),
        "p50": q(&s, 0.5),
        "p90": q(&s, 0.9),
        "p99": q(&s, 0.99),
        "max": s.last().copied().unwrap_or(f64::NAN),
    })
}

fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|s| s.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    format!("{cores} cores, {cpu}")
}

/// A new database on the PostgreSQL server `server`.
async fn fresh_postgres(server: &str, tag: &str) -> String {
    use sqlx::migrate::MigrateDatabase;
    static N: AtomicUsize = AtomicUsize::new(0);
    let name = format!(
        "hz_scale_{tag}_{}_{}",
        std::process::id(),
        N.fetch_add(1, Ordering::SeqCst)
    );
    let mut url = url::Url::parse(server).expect("HOMOGENIZER_TEST_POSTGRES is a URL");
    url.set_path(&format!("/{name}"));
    let url = url.to_string();
    sqlx::any::install_default_drivers();
    sqlx::Any::create_database(&url)
        .await
        .unwrap_or_else(|e| panic!("CREATE DATABASE {name}: {e}"));
    url
}

async fn drop_postgres(url: &str) {
    use sqlx::migrate::MigrateDatabase;
    if let Err(e) = sqlx::Any::force_drop_database(url).await {
        eprintln!("warning: cannot drop {url}: {e}");
    }
}

// ---------------------------------------------------------------- CPU accounting

/// Clock ticks per second of /proc's CPU times (`getconf CLK_TCK`; Linux: 100).
fn clk_tck() -> f64 {
    Command::new("getconf")
        .arg("CLK_TCK")
        .output()
        .ok()
        .and_then(|o| String::from_utf8_lossy(&o.stdout).trim().parse().ok())
        .unwrap_or(100.0)
}

/// The machine's CPU time so far (/proc/stat, ticks): (busy, all, steal).
fn machine_cpu() -> (f64, f64, f64) {
    let text = std::fs::read_to_string("/proc/stat").unwrap_or_default();
    let v: Vec<f64> = text
        .lines()
        .next()
        .unwrap_or("")
        .split_whitespace()
        .skip(1)
        .filter_map(|x| x.parse().ok())
        .collect();
    if v.len() < 8 {
        return (0.0, 0.0, 0.0);
    }
    // user nice system idle iowait irq softirq steal
    let (idle, steal) = (v[3] + v[4], v[7]);
    let all: f64 = v[..8].iter().sum();
    (all - idle - steal, all, steal)
}

/// Cores busy over the next `window` (others' load when we run nothing).
fn busy_cores(window: Duration) -> f64 {
    let (b0, a0, _) = machine_cpu();
    std::thread::sleep(window);
    let (b1, a1, _) = machine_cpu();
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get()) as f64;
    if a1 > a0 {
        (b1 - b0) / (a1 - a0) * cores
    } else {
        f64::NAN
    }
}

/// Waits up to `max_s` for a half second in which under 0.25 cores are busy
/// (a shared machine: other tenants' builds); returns the last load seen.
fn wait_quiet(max_s: f64) -> f64 {
    let deadline = Instant::now() + Duration::from_secs_f64(max_s);
    loop {
        let busy = busy_cores(Duration::from_millis(500));
        if busy < 0.25 || Instant::now() >= deadline {
            return busy;
        }
    }
}

/// utime + stime of a process (ticks); 0 if it is gone.
fn process_cpu(pid: u32) -> f64 {
    let Ok(text) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
        return 0.0;
    };
    // the fields after the parenthesised command name
    let rest = text.rsplit(')').next().unwrap_or("");
    let f: Vec<&str> = rest.split_whitespace().collect();
    let get = |i: usize| f.get(i).and_then(|x| x.parse::<f64>().ok()).unwrap_or(0.0);
    get(11) + get(12)
}

/// CPU ticks, by pid, of the PostgreSQL server listening on `port` (its
/// postmaster, found by the `port=` of its command line as `.ci/postgres`
/// starts it, and the postmaster's children: backends, checkpointer, WAL
/// writer). Empty if no such process is on this machine.
fn postgres_cpu(port: u16) -> std::collections::HashMap<u32, f64> {
    let mut procs = Vec::new(); // (pid, ppid, cmdline)
    for entry in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        if !std::fs::read_to_string(format!("/proc/{pid}/comm")).is_ok_and(|c| c.trim() == "postgres") {
            continue;
        }
        let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
        let ppid = stat
            .rsplit(')')
            .next()
            .and_then(|r| r.split_whitespace().nth(1))
            .and_then(|p| p.parse::<u32>().ok())
            .unwrap_or(0);
        let cmdline = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
        procs.push((pid, ppid, String::from_utf8_lossy(&cmdline).replace('\0', " ")));
    }
    let needle = format!("port={port} ");
    let Some(master) = procs
        .iter()
        .find(|(_, _, cmd)| format!("{cmd} ").contains(&needle))
        .map(|p| p.0)
    else {
        return Default::default();
    };
    procs
        .iter()
        .filter(|(pid, ppid, _)| *pid == master || *ppid == master)
        .map(|&(pid, _, _)| (pid, process_cpu(pid)))
        .collect()
}

/// CPU ticks the `postgres` processes used between two snapshots (a
/// process that ended in between is not counted).
fn postgres_delta(before: &std::collections::HashMap<u32, f64>, after: &std::collections::HashMap<u32, f64>) -> f64 {
    after
        .iter()
        .map(|(pid, t)| t - before.get(pid).copied().unwrap_or(0.0))
        .sum()
}

// ---------------------------------------------------------------- (a) end to end

/// A child process, stopped (SIGTERM, then SIGKILL) on drop.
struct Proc {
    child: Child,
    what: String,
}

impl Proc {
    fn alive(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(None))
    }

    fn stop(&mut self) {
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

fn start_api(database: &str, capacity: usize) -> (Proc, String) {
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
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let base = line
        .trim()
        .strip_prefix("listening on ")
        .unwrap_or_else(|| panic!("serve: unexpected first line {line:?}"))
        .to_string();
    let c = reqwest::blocking::Client::new();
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
fn start_worker(database: &str, index: usize, cache: &str) -> Proc {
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
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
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

struct E2e {
    workers: usize,
    jobs: usize,
    /// first submission to the last finished_at
    makespan_s: f64,
    submit_s: f64,
    jobs_per_s: f64,
    /// pipeline timings.total of each job
    job_s: Vec<f64>,
    /// started_at (claim) to finished_at (outcome stored), each job
    claim_to_finish_s: Vec<f64>,
    /// claim-to-finish less the pipeline's time: what the service adds per job
    overhead_s: Vec<f64>,
    /// jobs run by each worker process
    per_worker: Vec<usize>,
    /// first submission to the first claim (idle workers poll every --poll-interval-ms)
    first_pickup_s: f64,
    /// jobs / (last finish - first claim): throughput without the start-up
    steady_jobs_per_s: f64,
    /// a worker's outcome write to its next claim, each consecutive pair
    gap_ms: Vec<f64>,
    failed: usize,
    /// CPU seconds over the run (first submission to the last job seen
    /// terminal): the worker processes, the API process, PostgreSQL
    cpu_workers_s: f64,
    cpu_api_s: f64,
    cpu_postgres_s: f64,
    /// busy CPU seconds of the whole machine, and stolen by the hypervisor
    cpu_machine_s: f64,
    cpu_steal_s: f64,
    /// this benchmark's own CPU (HTTP client, polling)
    cpu_bench_s: f64,
    window_s: f64,
}

impl E2e {
    /// Cores that processes other than ours used during the run.
    fn others_cores(&self) -> f64 {
        (self.cpu_machine_s - self.cpu_workers_s - self.cpu_postgres_s - self.cpu_api_s - self.cpu_bench_s).max(0.0)
            / self.window_s
    }
}

fn e2e_run(rt: &tokio::runtime::Runtime, server: &str, workers: usize, jobs: usize, job: &str, cache: &str) -> E2e {
    let database = rt.block_on(fresh_postgres(server, "e2e"));
    let (mut api, base) = start_api(&database, jobs + 10);
    let mut procs: Vec<Proc> = (0..workers).map(|i| start_worker(&database, i, cache)).collect();
    let store = rt.block_on(Store::open(&database)).expect("open the database");

    let c = reqwest::blocking::Client::new();
    let pids: Vec<u32> = procs.iter().map(|p| p.child.id()).collect();
    let api_pid = api.child.id();
    let pg_port = url::Url::parse(server).ok().and_then(|u| u.port()).unwrap_or(5432);
    let cpu0 = (
        pids.iter().map(|&p| process_cpu(p)).sum::<f64>(),
        process_cpu(api_pid),
        postgres_cpu(pg_port),
        machine_cpu(),
        process_cpu(std::process::id()),
    );
    let t0_ms = now_ms();
    let t0 = Instant::now();
    let ids: Vec<String> = (0..jobs)
        .map(|_| {
            let r = c
                .post(format!("{base}/v1/jobs"))
                .header("content-type", "application/json")
                .body(job.to_string())
                .send()
                .expect("POST /v1/jobs");
            assert_eq!(r.status(), 202, "POST /v1/jobs: {}", r.text().unwrap_or_default());
            let v: Value = r.json().unwrap();
            v["id"].as_str().unwrap().to_string()
        })
        .collect();
    let submit_s = t0.elapsed().as_secs_f64();

    let deadline = Instant::now() + Duration::from_secs(60 + 3 * jobs as u64);
    loop {
        let counts = rt.block_on(store.counts()).expect("count jobs");
        let done: i64 = counts.iter().filter(|(s, _)| s.is_terminal()).map(|(_, n)| n).sum();
        if done as usize >= jobs {
            break;
        }
        assert!(Instant::now() < deadline, "timed out: {counts:?}");
        for p in procs.iter_mut().chain(std::iter::once(&mut api)) {
            assert!(p.alive(), "{} exited during the run", p.what);
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let window_s = t0.elapsed().as_secs_f64();
    let tck = clk_tck();
    let m1 = machine_cpu();
    let cpu_workers_s = (pids.iter().map(|&p| process_cpu(p)).sum::<f64>() - cpu0.0) / tck;
    let cpu_api_s = (process_cpu(api_pid) - cpu0.1) / tck;
    let cpu_postgres_s = postgres_delta(&cpu0.2, &postgres_cpu(pg_port)) / tck;
    let (cpu_machine_s, cpu_steal_s) = ((m1.0 - cpu0.3.0) / tck, (m1.2 - cpu0.3.2) / tck);
    let cpu_bench_s = (process_cpu(std::process::id()) - cpu0.4) / tck;

    let mut out = E2e {
        workers,
        jobs,
        makespan_s: 0.0,
        submit_s,
        jobs_per_s: 0.0,
        job_s: Vec::new(),
        claim_to_finish_s: Vec::new(),
        overhead_s: Vec::new(),
        per_worker: vec![0; workers],
        first_pickup_s: 0.0,
        steady_jobs_per_s: 0.0,
        gap_ms: Vec::new(),
        failed: 0,
        cpu_workers_s,
        cpu_api_s,
        cpu_postgres_s,
        cpu_machine_s,
        cpu_steal_s,
        cpu_bench_s,
        window_s,
    };
    let mut last_finish = t0_ms;
    let mut first_start = i64::MAX;
    // (worker, started_at, finished_at) of each job
    let mut spans: Vec<(usize, i64, i64)> = Vec::new();
    for id in &ids {
        let row = rt.block_on(store.get(id)).unwrap().expect("the job exists");
        if row.status != Status::Succeeded {
            out.failed += 1;
            eprintln!(
                "warning: job {id} {}: {:?} {:?}",
                row.status.as_str(),
                row.error_code,
                row.error_message
            );
            continue;
        }
        let runs = rt.block_on(store.runs(id)).unwrap();
        assert_eq!(runs.len(), 1, "job {id} was claimed {} times", runs.len());
        let (started, finished) = (row.started_at.unwrap(), row.finished_at.unwrap());
        last_finish = last_finish.max(finished);
        first_start = first_start.min(started);
        let total = row
            .timings
            .as_ref()
            .and_then(|t| t["total"].as_f64())
            .expect("timings.total");
        let wall = (finished - started) as f64 / 1e3;
        out.job_s.push(total);
        out.claim_to_finish_s.push(wall);
        out.overhead_s.push(wall - total);
        if let Some(w) = row
            .worker
            .as_deref()
            .and_then(|w| w.strip_prefix("bench"))
            .and_then(|w| w.split('/').next())
            .and_then(|w| w.parse::<usize>().ok())
        {
            out.per_worker[w] += 1;
            spans.push((w, started, finished));
        }
    }
    let ok = (jobs - out.failed) as f64;
    out.makespan_s = (last_finish - t0_ms) as f64 / 1e3;
    out.jobs_per_s = ok / out.makespan_s;
    out.first_pickup_s = (first_start - t0_ms) as f64 / 1e3;
    out.steady_jobs_per_s = ok / ((last_finish - first_start) as f64 / 1e3);
    spans.sort();
    for pair in spans.windows(2) {
        if pair[0].0 == pair[1].0 {
            out.gap_ms.push((pair[1].1 - pair[0].2) as f64);
        }
    }

    rt.block_on(store.close());
    for p in procs.iter_mut() {
        p.stop();
    }
    api.stop();
    drop(procs);
    rt.block_on(drop_postgres(&database));
    out
}

// ---------------------------------------------------------------- (b) claims

struct Claims {
    backend: &'static str,
    payload: &'static str,
    claimers: usize,
    jobs: usize,
    wall_s: f64,
    claim_ms: Vec<f64>,
    succeed_ms: Vec<f64>,
}

async fn fill(store: &Store, n: usize) {
    let next = Arc::new(AtomicUsize::new(0));
    let tasks: Vec<_> = (0..8)
        .map(|_| {
            let (store, next) = (store.clone(), next.clone());
            tokio::spawn(async move {
                while next.fetch_add(1, Ordering::SeqCst) < n {
                    let id = uuid::Uuid::new_v4().to_string();
                    match store.insert(&id, "{}", None, &[], u32::MAX).await {
                        Ok(Insert::Created(_)) => {}
                        Ok(_) => panic!("insert: queue full or duplicate"),
                        Err(e) => panic!("insert: {e}"),
                    }
                }
            })
        })
        .collect();
    for t in tasks {
        t.await.unwrap();
    }
}

async fn claims_run(
    (backend, payload): (&'static str, &'static str),
    database: &str,
    claimers: usize,
    jobs: usize,
    result: Arc<String>,
) -> Claims {
    let store = Store::open(database).await.expect("open the database");
    fill(&store, jobs).await;
    let t = Instant::now();
    let tasks: Vec<_> = (0..claimers)
        .map(|i| {
            let (store, result) = (store.clone(), result.clone());
            tokio::spawn(async move {
                let name = format!("claimer{i}");
                let (mut claim_ms, mut succeed_ms) = (Vec::new(), Vec::new());
                loop {
                    let t1 = Instant::now();
                    let Some(c) = store.claim(&name, 60_000).await.expect("claim") else {
                        break;
                    };
                    let t2 = Instant::now();
                    let ok = store
                        .succeed(&c.row.id, &c.lease, &result, "{}")
                        .await
                        .expect("succeed");
                    assert!(ok, "the lease was lost");
                    claim_ms.push((t2 - t1).as_secs_f64() * 1e3);
                    succeed_ms.push(t2.elapsed().as_secs_f64() * 1e3);
                }
                (claim_ms, succeed_ms)
            })
        })
        .collect();
    let mut out = Claims {
        backend,
        payload,
        claimers,
        jobs,
        wall_s: 0.0,
        claim_ms: Vec::new(),
        succeed_ms: Vec::new(),
    };
    for task in tasks {
        let (c, s) = task.await.unwrap();
        out.claim_ms.extend(c);
        out.succeed_ms.extend(s);
    }
    out.wall_s = t.elapsed().as_secs_f64();
    assert_eq!(out.claim_ms.len(), jobs, "every row claimed once");
    let succeeded = store
        .counts()
        .await
        .unwrap()
        .into_iter()
        .find(|(s, _)| *s == Status::Succeeded)
        .map_or(0, |(_, n)| n);
    assert_eq!(succeeded as usize, jobs);
    store.close().await;
    out
}

/// Latency (ms) of the statements a worker runs besides claim and succeed:
/// a heartbeat with progress, a claim on an empty queue (an idle poll), a
/// reap pass with nothing to reap.
async fn other_ops(database: &str, samples: usize) -> Value {
    let store = Store::open(database).await.expect("open the database");
    fill(&store, 1).await;
    let c = store.claim("hb", 60_000).await.unwrap().expect("a job");
    let mut hb = Vec::new();
    for i in 0..samples {
        let t = Instant::now();
        let r = store
            .heartbeat(&c.row.id, &c.lease, 60_000, Some(("fit", i as f64 / samples as f64)))
            .await
            .unwrap();
        assert_eq!(r, Some(false));
        hb.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let mut idle = Vec::new();
    for _ in 0..samples {
        let t = Instant::now();
        assert!(store.claim("idle", 60_000).await.unwrap().is_none());
        idle.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let mut reap = Vec::new();
    for _ in 0..samples {
        let t = Instant::now();
        assert!(store.reap(3).await.unwrap().is_empty());
        reap.push(t.elapsed().as_secs_f64() * 1e3);
    }
    store.succeed(&c.row.id, &c.lease, "{}", "{}").await.unwrap();
    store.close().await;
    json!({ "heartbeat_ms": dist(&hb), "idle_claim_ms": dist(&idle), "reap_ms": dist(&reap) })
}

// ---------------------------------------------------------------- main

fn main() {
    let args = parse_args();
    let Some(server) = std::env::var("HOMOGENIZER_TEST_POSTGRES")
        .ok()
        .filter(|s| !s.is_empty())
    else {
        eprintln!(
            "scale_out needs a PostgreSQL server: HOMOGENIZER_TEST_POSTGRES is not set.\n\
             start one: export HOMOGENIZER_TEST_POSTGRES=$(.ci/postgres)"
        );
        std::process::exit(2);
    };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let machine = machine();
    println!("scale_out on {machine}; PostgreSQL {}", url_host(&server));
    // others' load skews every number here: say how busy the machine was before we started
    let idle_busy = busy_cores(Duration::from_secs(1));
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    println!("before the benchmark: {idle_busy:.2} of {cores} cores busy (others' load)");
    if idle_busy > 0.2 {
        println!("WARNING: the machine is not idle: the numbers below include others' load");
    }
    let mut report = json!({ "bench": "scale_out", "machine": machine, "busy_cores_before": idle_busy });

    let mut small = Scene::BarSwing.job_with_fine_cells([2, 2, 6]);
    small.method.modes = 4;
    let job = serde_json::to_string(&small).unwrap();
    if args.e2e {
        println!(
            "\n(a) end to end: {} small jobs (bar-swing 2x2x6, 4 modes, {} bytes) per run, 1 `serve --role api`, \
             W `worker --workers 1 --threads 1 --cache {}`, default --poll-interval-ms 250; {} repeats, fresh database each",
            args.jobs,
            job.len(),
            args.cache,
            args.repeats
        );
        let mut rows = Vec::new();
        let mut discards = Vec::new();
        for &w in &args.workers {
            let (mut runs, mut discarded) = (Vec::<E2e>::new(), Vec::<E2e>::new());
            while runs.len() < args.repeats && runs.len() + discarded.len() < args.repeats + args.retries {
                if args.wait_quiet_s > 0.0 {
                    let busy = wait_quiet(args.wait_quiet_s);
                    if busy >= 0.25 {
                        println!("  (the machine stayed busy: {busy:.2} cores before this run)");
                    }
                }
                let run = e2e_run(&rt, &server, w, args.jobs, &job, &args.cache);
                let others = run.others_cores();
                let verdict = if others > args.max_others { "DISCARDED" } else { "kept" };
                println!(
                    "  W={w} run {}: {:.2} jobs/s (makespan {:.2} s, submit {:.2} s, first claim after {:.2} s, \
                     {:.2} jobs/s from first claim), per worker {:?}, failed {}; others used {others:.2} cores: {verdict}",
                    runs.len() + discarded.len() + 1,
                    run.jobs_per_s,
                    run.makespan_s,
                    run.submit_s,
                    run.first_pickup_s,
                    run.steady_jobs_per_s,
                    run.per_worker,
                    run.failed
                );
                if others > args.max_others {
                    discarded.push(run);
                } else {
                    runs.push(run);
                }
            }
            if runs.len() < args.repeats {
                // never quiet enough: the least disturbed of the discarded runs fill in
                discarded.sort_by(|a, b| a.others_cores().total_cmp(&b.others_cores()));
                let missing = args.repeats - runs.len();
                println!("  W={w}: {missing} run(s) disturbed by others' load are counted");
                runs.extend(discarded.drain(..missing.min(discarded.len())));
            }
            discards.push(discarded.iter().map(|x| x.jobs_per_s).collect::<Vec<_>>());
            rows.push(runs);
        }
        println!(
            "\n| workers | jobs/s (median) | jobs/s (runs) | jobs/s from first claim (median) | makespan s (median) | job s mean / p50 / p90 / max | claim->finish s p50 / p90 | in-job overhead ms p50 / p90 | between jobs ms p50 / p90 |"
        );
        println!("|---|---|---|---|---|---|---|---|---|");
        let base = rows
            .first()
            .map(|r| q(&sorted(r.iter().map(|x| x.jobs_per_s).collect()), 0.5));
        let mut json_rows = Vec::new();
        for runs in &rows {
            let tput = sorted(runs.iter().map(|x| x.jobs_per_s).collect());
            let med = q(&tput, 0.5);
            let make = sorted(runs.iter().map(|x| x.makespan_s).collect());
            let job_s = sorted(runs.iter().flat_map(|x| x.job_s.clone()).collect());
            let c2f = sorted(runs.iter().flat_map(|x| x.claim_to_finish_s.clone()).collect());
            let ovh = sorted(runs.iter().flat_map(|x| x.overhead_s.clone()).collect());
            let steady = sorted(runs.iter().map(|x| x.steady_jobs_per_s).collect());
            let gap = sorted(runs.iter().flat_map(|x| x.gap_ms.clone()).collect());
            let pickup = sorted(runs.iter().map(|x| x.first_pickup_s).collect());
            println!(
                "| {} | {:.2}{} | {} | {:.2} | {:.2} | {:.3} / {:.3} / {:.3} / {:.3} | {:.3} / {:.3} | {:.0} / {:.0} | {:.0} / {:.0} |",
                runs[0].workers,
                med,
                base.map_or(String::new(), |b| format!(" ({:.2}x)", med / b)),
                tput.iter().map(|t| format!("{t:.2}")).collect::<Vec<_>>().join(", "),
                q(&steady, 0.5),
                q(&make, 0.5),
                mean(&job_s),
                q(&job_s, 0.5),
                q(&job_s, 0.9),
                job_s.last().copied().unwrap_or(f64::NAN),
                q(&c2f, 0.5),
                q(&c2f, 0.9),
                q(&ovh, 0.5) * 1e3,
                q(&ovh, 0.9) * 1e3,
                q(&gap, 0.5),
                q(&gap, 0.9),
            );
            json_rows.push(json!({
                "workers": runs[0].workers,
                "jobs": runs[0].jobs,
                "repeats": runs.len(),
                "jobs_per_s_median": med,
                "jobs_per_s": tput,
                "makespan_s": make,
                "job_s": dist(&job_s),
                "claim_to_finish_s": dist(&c2f),
                "overhead_s": dist(&ovh),
                "between_jobs_ms": dist(&gap),
                "first_claim_s": pickup,
                "jobs_per_s_from_first_claim": steady,
                "per_worker": runs.iter().map(|x| x.per_worker.clone()).collect::<Vec<_>>(),
                "failed": runs.iter().map(|x| x.failed).sum::<usize>(),
                "discarded_jobs_per_s": discards[json_rows.len()],
            }));
        }
        println!(
            "\nCPU over each run (first submission to the last job seen finished), medians of the repeats; \
             {cores} cores; others = every other process on the machine (other tenants):\n\n| workers | machine busy (cores) | workers CPU s/job | PostgreSQL CPU ms/job | API CPU ms/job | benchmark client ms/job | others (cores) | steal (cores) |",
            cores = std::thread::available_parallelism().map_or(1, |n| n.get())
        );
        println!("|---|---|---|---|---|---|---|---|");
        for (runs, row) in rows.iter().zip(json_rows.iter_mut()) {
            let med = |f: &dyn Fn(&E2e) -> f64| q(&sorted(runs.iter().map(f).collect()), 0.5);
            let per_job = |x: &E2e, v: f64| v / (x.jobs - x.failed).max(1) as f64;
            let busy = med(&|x| x.cpu_machine_s / x.window_s);
            let workers_s = med(&|x| per_job(x, x.cpu_workers_s));
            let pg_ms = med(&|x| per_job(x, x.cpu_postgres_s)) * 1e3;
            let api_ms = med(&|x| per_job(x, x.cpu_api_s)) * 1e3;
            let bench_ms = med(&|x| per_job(x, x.cpu_bench_s)) * 1e3;
            let others = med(&|x| x.others_cores());
            let steal = med(&|x| x.cpu_steal_s / x.window_s);
            println!(
                "| {} | {busy:.2} | {workers_s:.3} | {pg_ms:.1} | {api_ms:.1} | {bench_ms:.1} | {others:.2} | {steal:.2} |",
                runs[0].workers
            );
            row["cpu"] = json!({
                "machine_busy_cores": busy,
                "workers_s_per_job": workers_s,
                "postgres_ms_per_job": pg_ms,
                "api_ms_per_job": api_ms,
                "bench_client_ms_per_job": bench_ms,
                "others_cores": others,
                "steal_cores": steal,
            });
        }
        // the model from the first configuration's numbers: each worker
        // finishes a job every (claim-to-finish + between-jobs) seconds,
        // and the machine's cores cap the sum by CPU seconds per job
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get()) as f64;
        if let Some(first) = rows.first() {
            let c2f: Vec<f64> = first.iter().flat_map(|x| x.claim_to_finish_s.clone()).collect();
            let gap: Vec<f64> = first.iter().flat_map(|x| x.gap_ms.clone()).collect();
            let cycle = mean(&c2f) + if gap.is_empty() { 0.0 } else { mean(&gap) / 1e3 };
            let cpu = first
                .iter()
                .map(|x| (x.cpu_workers_s + x.cpu_postgres_s + x.cpu_api_s) / (x.jobs - x.failed).max(1) as f64)
                .sum::<f64>()
                / first.len() as f64;
            println!(
                "\nmodel from the W={} runs: a worker's cycle (claim to finish + between jobs, means) {cycle:.3} s; \
                 CPU per job (workers + PostgreSQL + API) {cpu:.3} s; jobs/s = min(W / cycle, {cores} cores / CPU per job)\n\n\
                 | workers | measured jobs/s (from first claim) | W / cycle | cores / CPU | model |\n|---|---|---|---|---|",
                first[0].workers
            );
            for (runs, row) in rows.iter().zip(json_rows.iter_mut()) {
                let w = runs[0].workers as f64;
                let measured = q(&sorted(runs.iter().map(|x| x.steady_jobs_per_s).collect()), 0.5);
                let (a, b) = (w / cycle, cores / cpu);
                println!("| {w} | {measured:.2} | {a:.2} | {b:.2} | {:.2} |", a.min(b));
                row["model_jobs_per_s"] = json!(a.min(b));
            }
            report["model"] = json!({ "cycle_s": cycle, "cpu_s_per_job": cpu, "cores": cores });
        }
        report["e2e"] = json!({ "cache": args.cache, "rows": json_rows });
    }

    if args.claims {
        // the result a small job really writes (the 702 coarse elements' fits: most of it)
        let result = homogenizer::pipeline::run(&small, None, &|_, _| {}).expect("the small job runs");
        let result = Arc::new(serde_json::to_string(&result).unwrap());
        let tiny = Arc::new("{}".to_string());
        println!(
            "\n(b) the database's limit: queued rows of a 2-byte job, Store::claim + Store::succeed each, with a \
             2-byte result ({} rows) or the small job's real result ({} bytes, {} rows); C concurrent claimers \
             (tokio tasks, one Store = one pool of 8 connections), fresh database each",
            args.claim_jobs,
            result.len(),
            args.claim_jobs_result
        );
        let tmp = std::env::temp_dir().join(format!("homogenizer-scale-out-{}", std::process::id()));
        std::fs::create_dir_all(&tmp).unwrap();
        let mut results = Vec::new();
        let mut others = serde_json::Map::new();
        let mut n = 0;
        let pg_port = url::Url::parse(&server).ok().and_then(|u| u.port()).unwrap_or(5432);
        let mut others_load = Vec::new();
        for backend in ["postgres", "sqlite"] {
            for (payload, text, rows) in [
                ("2 B", &tiny, args.claim_jobs),
                ("result", &result, args.claim_jobs_result),
            ] {
                if rows == 0 {
                    continue;
                }
                for &c in &args.claimers {
                    // a run disturbed by others' load is run again; the least disturbed one counts
                    let mut best: Option<(Claims, f64)> = None;
                    for _ in 0..=args.retries {
                        n += 1;
                        if args.wait_quiet_s > 0.0 {
                            wait_quiet(args.wait_quiet_s);
                        }
                        let database = match backend {
                            "postgres" => rt.block_on(fresh_postgres(&server, "claims")),
                            _ => tmp.join(format!("claims-{n}.db")).to_string_lossy().into_owned(),
                        };
                        let before = (machine_cpu(), process_cpu(std::process::id()), postgres_cpu(pg_port));
                        let r = rt.block_on(claims_run((backend, payload), &database, c, rows, text.clone()));
                        let (m, me) = (machine_cpu(), process_cpu(std::process::id()));
                        let pg = postgres_delta(&before.2, &postgres_cpu(pg_port));
                        // includes filling the queue: others' share of the machine while this ran
                        let load = if m.1 > before.0.1 {
                            ((m.0 - before.0.0) - (me - before.1) - pg).max(0.0) / (m.1 - before.0.1) * cores as f64
                        } else {
                            f64::NAN
                        };
                        let disturbed = !(load <= args.max_others);
                        println!(
                            "  {backend} {payload} C={c}: {:.0} jobs/s ({:.2} s); others used {load:.2} cores{}",
                            r.jobs as f64 / r.wall_s,
                            r.wall_s,
                            if disturbed {
                                ": DISCARDED unless no better run"
                            } else {
                                ""
                            }
                        );
                        if !others.contains_key(backend) {
                            others.insert(backend.into(), rt.block_on(other_ops(&database, 200)));
                        }
                        match backend {
                            "postgres" => rt.block_on(drop_postgres(&database)),
                            _ => {
                                for ext in ["", "-wal", "-shm"] {
                                    let _ = std::fs::remove_file(format!("{database}{ext}"));
                                }
                            }
                        }
                        if best.as_ref().is_none_or(|(_, l)| !(*l <= load)) {
                            best = Some((r, load));
                        }
                        if !disturbed {
                            break;
                        }
                    }
                    let (r, load) = best.expect("one run at least");
                    others_load.push(load);
                    results.push(r);
                }
            }
        }
        let _ = std::fs::remove_dir_all(&tmp);
        println!(
            "\n| backend | result | claimers | claim+succeed /s | claim ms p50 / p99 | succeed ms p50 / p99 | others (cores) |"
        );
        println!("|---|---|---|---|---|---|---|");
        let mut json_rows = Vec::new();
        for (r, load) in results.iter().zip(&others_load) {
            let (c, s) = (sorted(r.claim_ms.clone()), sorted(r.succeed_ms.clone()));
            let rate = r.jobs as f64 / r.wall_s;
            println!(
                "| {} | {} | {} | {:.0} | {:.2} / {:.2} | {:.2} / {:.2} | {load:.2} |",
                r.backend,
                r.payload,
                r.claimers,
                rate,
                q(&c, 0.5),
                q(&c, 0.99),
                q(&s, 0.5),
                q(&s, 0.99)
            );
            json_rows.push(json!({
                "backend": r.backend,
                "result": r.payload,
                "claimers": r.claimers,
                "jobs": r.jobs,
                "jobs_per_s": rate,
                "claim_ms": dist(&c),
                "succeed_ms": dist(&s),
                "others_cores": load,
            }));
        }
        println!("\nother statements of a worker, one at a time (ms p50 / p99):");
        for (backend, v) in &others {
            let f = |k: &str| {
                format!(
                    "{:.2} / {:.2}",
                    v[k]["p50"].as_f64().unwrap(),
                    v[k]["p99"].as_f64().unwrap()
                )
            };
            println!(
                "  {backend}: heartbeat {}, idle claim (empty queue) {}, reap (nothing to reap) {}",
                f("heartbeat_ms"),
                f("idle_claim_ms"),
                f("reap_ms")
            );
        }
        report["claims"] = json!({ "result_bytes": result.len(), "rows": json_rows, "other_ops": others });
    }
    println!("\n{report}");
}

/// host:port of a URL (no user or password in the output).
fn url_host(server: &str) -> String {
    url::Url::parse(server)
        .ok()
        .map(|u| format!("{}:{}", u.host_str().unwrap_or("?"), u.port().unwrap_or(5432)))
        .unwrap_or_else(|| "?".into())
}
