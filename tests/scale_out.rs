//! Scale-out: several `homogenizer worker` and `homogenizer serve --role api`
//! processes on one database, checked over HTTP and against the database's
//! own record (`Store::runs`, `result_count`, `cache_len`), and the queue's
//! fencing at the store level.
//!
//! Every test runs on PostgreSQL (the scale-out backend; skipped without
//! `HOMOGENIZER_TEST_POSTGRES`) and on SQLite (one file shared by the
//! processes).

mod service_common;

use std::collections::{BTreeSet, HashMap};
use std::time::{Duration, Instant};

use homogenizer::scenes::Scene;
use homogenizer::service::store::{Insert, JobRow, Run, Status, Store, now_ms};
use reqwest::blocking::Client;
use serde_json::{Value, json};
use service_common::*;

/// The database's own record, read through the service's store.
struct Db {
    rt: tokio::runtime::Runtime,
    store: Store,
}

impl Db {
    fn open(database: &str) -> Self {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        let store = rt.block_on(Store::open(database)).unwrap();
        Db { rt, store }
    }

    fn get(&self, id: &str) -> JobRow {
        self.rt
            .block_on(self.store.get(id))
            .unwrap()
            .unwrap_or_else(|| panic!("no job {id} in the database"))
    }

    fn runs(&self, id: &str) -> Vec<Run> {
        self.rt.block_on(self.store.runs(id)).unwrap()
    }

    fn result_count(&self, id: &str) -> i64 {
        self.rt.block_on(self.store.result_count(id)).unwrap()
    }

    fn cache_len(&self) -> i64 {
        self.rt.block_on(self.store.cache_len()).unwrap()
    }

    /// Waits until every job in `ids` is terminal; their rows.
    fn wait_terminal(&self, ids: &[String], timeout: Duration) -> Vec<JobRow> {
        let deadline = Instant::now() + timeout;
        loop {
            let rows: Vec<JobRow> = ids.iter().map(|id| self.get(id)).collect();
            if rows.iter().all(|r| r.status.is_terminal()) {
                return rows;
            }
            let open: Vec<(&str, Status)> = rows
                .iter()
                .filter(|r| !r.status.is_terminal())
                .map(|r| (r.id.as_str(), r.status))
                .collect();
            assert!(Instant::now() < deadline, "timed out; not finished: {open:?}");
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

/// Submits `job` to the node at `base`; its id.
fn submit(c: &Client, base: &str, job: &Value) -> String {
    let r = post_job(c, &format!("{base}/v1/jobs"), job);
    assert_eq!(r.status(), 202);
    let view: Value = r.json().unwrap();
    view["id"].as_str().unwrap().to_string()
}

fn result_of(c: &Client, base: &str, id: &str) -> (String, Value) {
    let r = c.get(format!("{base}/v1/jobs/{id}/result")).send().unwrap();
    assert_eq!(r.status(), 200, "result of {id} on {base}");
    let text = r.text().unwrap();
    let value = serde_json::from_str(&text).unwrap();
    (text, value)
}

/// `small_job` on a fine model of its own (the stiff material's Young's
/// modulus scaled): a different fine-cache key for each `i`.
fn small_variant(i: usize) -> Value {
    let mut job = small_job();
    let e = &mut job["fine_mesh"]["materials"][0]["youngs_modulus"];
    *e = json!(e.as_f64().unwrap() * (1.0 + 0.01 * i as f64));
    job
}

/// A job that runs for several seconds, to be cancelled while it runs.
fn slower_job() -> Value {
    serde_json::to_value(Scene::BarSwing.job_with_fine_cells([8, 8, 40])).unwrap()
}

fn worker_args<'a>(node: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec!["--node-name", node, "--workers", "1", "--threads", "1"];
    args.extend_from_slice(extra);
    args
}

/// Results equal except the wall times and the cache diagnostics.
fn comparable(mut result: Value) -> Value {
    let obj = result.as_object_mut().unwrap();
    obj.remove("timings_s");
    let diag = obj.get_mut("diagnostics").unwrap().as_object_mut().unwrap();
    diag.remove("cache_hit");
    diag.remove("cache_key");
    result
}

fn three_worker_processes_share_the_queue_and_run_each_job_once(backend: Backend) {
    let dir = TempDir::new("scale-3w");
    let db = fresh_database(backend, dir.path());
    let nodes = ["node-a", "node-b", "node-c"];
    // the four processes migrate the fresh database at once (PostgreSQL: under
    // sqlx's advisory lock; SQLite: the store retries what another process applied)
    // node-a also serves its health and metrics
    let workers: Vec<Process> = nodes
        .iter()
        .map(|n| {
            let ops: &[&str] = if *n == "node-a" {
                &["--metrics-bind", "127.0.0.1:0"]
            } else {
                &[]
            };
            Process::worker(&db, &worker_args(n, ops))
        })
        .collect();
    let api = Process::start(&db, &["--role", "api"]);
    let c = client();
    let ids: Vec<String> = (0..30).map(|i| submit(&c, &api.base, &small_variant(i))).collect();
    assert_eq!(ids.iter().collect::<BTreeSet<_>>().len(), 30);

    let store = Db::open(&db);
    let rows = store.wait_terminal(&ids, Duration::from_secs(120));
    let mut ran_on = BTreeSet::new();
    for row in &rows {
        assert_eq!(row.status, Status::Succeeded, "{row:?}");
        assert_eq!(row.attempts, 1, "{row:?}");
        let runs = store.runs(&row.id);
        assert_eq!(runs.len(), 1, "one claim per job: {runs:?}");
        let run = &runs[0];
        assert_eq!(run.attempt, 1, "{run:?}");
        assert_eq!(run.outcome.as_deref(), Some("succeeded"), "{run:?}");
        assert!(run.finished_at.is_some_and(|f| f >= run.started_at), "{run:?}");
        assert_eq!(row.worker.as_deref(), Some(run.worker.as_str()));
        let node = run
            .worker
            .strip_suffix("/w0")
            .unwrap_or_else(|| panic!("worker {}", run.worker));
        assert!(nodes.contains(&node), "{run:?}");
        ran_on.insert(node.to_string());
        assert_eq!(store.result_count(&row.id), 1);
    }
    assert_eq!(
        ran_on,
        nodes.iter().map(|n| n.to_string()).collect::<BTreeSet<_>>(),
        "every worker process took jobs"
    );
    // 30 fine models of their own, each computed once
    assert_eq!(store.cache_len(), 30);
    // node-a's own metrics count what the database says it ran; it has no job API
    let by_a = rows.iter().filter(|r| r.worker.as_deref() == Some("node-a/w0")).count();
    let metrics = c.get(workers[0].url("/metrics")).send().unwrap().text().unwrap();
    assert!(
        metrics.contains(&format!(
            "homogenizer_jobs_finished_total{{status=\"succeeded\"}} {by_a}\n"
        )),
        "node-a ran {by_a} jobs; its metrics:\n{metrics}"
    );
    assert!(metrics.contains("homogenizer_workers 1\n"), "{metrics}");
    assert_eq!(c.get(workers[0].url("/readyz")).send().unwrap().status(), 200);
    assert_eq!(c.get(workers[0].url("/v1/jobs")).send().unwrap().status(), 404);
    for id in ids.iter().take(3) {
        let (_, result) = result_of(&c, &api.base, id);
        assert_eq!(result["diagnostics"]["cache_hit"], false);
    }
    for w in workers {
        assert!(w.terminate(), "a worker exits cleanly at SIGTERM");
    }
    assert!(api.terminate());
}

fn a_worker_killed_mid_job_loses_it_to_another_worker_after_its_lease(backend: Backend) {
    let dir = TempDir::new("scale-kill");
    let db = fresh_database(backend, dir.path());
    let api = Process::start(&db, &["--role", "api"]);
    // 2 s: with 1 s (heartbeats every 0.25 s, self-fencing at 0.9 s) a loaded
    // 2-core box could make the surviving worker give up its run too
    let lease = ["--lease-seconds", "2", "--metrics-bind", "127.0.0.1:0"];
    let mut workers: HashMap<&str, Process> = ["node-a", "node-b"]
        .into_iter()
        .map(|n| (n, Process::worker(&db, &worker_args(n, &lease))))
        .collect();
    let c = client();
    let id = submit(&c, &api.base, &slow_job());
    let url = api.url(&format!("/v1/jobs/{id}"));
    let running = wait_for(&c, &url, Duration::from_secs(60), |j| {
        j["status"] == "running" && !j["stage"].is_null()
    });
    let holder = running["worker"].as_str().unwrap().to_string();
    let node = holder.strip_suffix("/w0").unwrap();
    let other = if node == "node-a" { "node-b" } else { "node-a" };
    let killed_at = now_ms();
    workers.remove(node).unwrap().kill9();

    let done = wait_for(&c, &url, Duration::from_secs(120), terminal);
    assert_eq!(done["status"], "succeeded", "{done}");
    assert_eq!(done["attempts"], 2, "{done}");
    assert_eq!(done["worker"], format!("{other}/w0"));

    let store = Db::open(&db);
    let runs = store.runs(&id);
    assert_eq!(runs.len(), 2, "{runs:?}");
    assert_eq!(runs[0].worker, holder);
    assert_eq!(runs[0].attempt, 1);
    assert_eq!(runs[0].outcome.as_deref(), Some("lease_expired"), "{runs:?}");
    assert_eq!(runs[1].worker, format!("{other}/w0"));
    assert_eq!(runs[1].attempt, 2);
    assert_eq!(runs[1].outcome.as_deref(), Some("succeeded"), "{runs:?}");
    assert_ne!(runs[0].lease, runs[1].lease);
    // taken back when the lease (2 s after the killed worker's last heartbeat,
    // which was at most a heartbeat period, 0.5 s, before the kill) expired
    let reaped = runs[0].finished_at.unwrap();
    assert!(
        reaped >= killed_at + 1500,
        "reaped {} ms after the kill",
        reaped - killed_at
    );
    assert!(runs[1].started_at >= reaped, "{runs:?}");
    assert_eq!(store.result_count(&id), 1);
    let row = store.get(&id);
    assert_eq!((row.status, row.attempts), (Status::Succeeded, 2));
    let (_, result) = result_of(&c, &api.base, &id);
    assert!(!result["elements"].as_array().unwrap().is_empty());
    // the survivor's metrics say it took a job back
    let survivor = workers.remove(other).unwrap();
    let metrics = c.get(survivor.url("/metrics")).send().unwrap().text().unwrap();
    assert!(
        metrics.contains("homogenizer_jobs_taken_back_total{outcome=\"requeued\"} 1\n"),
        "{metrics}"
    );
    assert!(metrics.contains("homogenizer_lease_lost_total 0\n"), "{metrics}");
    assert!(survivor.terminate());
}

fn two_api_nodes_answer_for_every_job(backend: Backend) {
    let dir = TempDir::new("scale-2api");
    let db = fresh_database(backend, dir.path());
    let one = Process::start(&db, &["--role", "api"]);
    let two = Process::start(&db, &["--role", "api"]);
    let c = client();

    // submitted to node 1 while no worker runs: node 2 sees it queued
    let id = submit(&c, &one.base, &small_job());
    let on_two = get_json(&c, &two.url(&format!("/v1/jobs/{id}")));
    assert_schema("JobStatus", &on_two);
    assert_eq!(on_two["status"], "queued");
    assert_eq!(on_two["attempts"], 0);
    let list = get_json(&c, &two.url("/v1/jobs"));
    let listed: Vec<&str> = list["jobs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j["id"].as_str().unwrap())
        .collect();
    assert_eq!(listed, [id.as_str()]);

    // node 2's event stream follows the job that a worker elsewhere runs
    let events = c.get(two.url(&format!("/v1/jobs/{id}/events"))).send().unwrap();
    assert_eq!(events.status(), 200);
    let worker = Process::worker(&db, &worker_args("node-w", &[]));
    let text = events.text().unwrap();
    let parsed = sse_events(&text);
    let (first_kind, first) = parsed.first().unwrap();
    assert_eq!(
        (first_kind.as_str(), &first["status"]),
        ("job", &json!("queued")),
        "{text}"
    );
    let (last_kind, last) = parsed.last().unwrap();
    assert_eq!(last_kind, "job", "{text}");
    assert_eq!(last["status"], "succeeded", "{text}");
    assert_eq!(last["worker"], "node-w/w0", "{text}");
    for (kind, data) in &parsed {
        match kind.as_str() {
            "job" => assert_schema("JobStatus", data),
            "progress" => assert_schema("ProgressEvent", data),
            other => panic!("unexpected event {other}"),
        }
    }
    // both nodes show the same job and the same result, byte for byte
    assert_eq!(
        get_json(&c, &one.url(&format!("/v1/jobs/{id}"))),
        get_json(&c, &two.url(&format!("/v1/jobs/{id}")))
    );
    let (from_one, _) = result_of(&c, &one.base, &id);
    let (from_two, result) = result_of(&c, &two.base, &id);
    assert_eq!(from_one, from_two);
    assert_schema("Result", &result);

    // a job running on the worker, cancelled through node 2 (the worker reads
    // the request at its heartbeat); a queued one cancelled through node 2
    let slow = submit(&c, &one.base, &slower_job());
    wait_for(
        &c,
        &two.url(&format!("/v1/jobs/{slow}")),
        Duration::from_secs(60),
        |j| j["status"] == "running" && !j["stage"].is_null(),
    );
    let queued = submit(&c, &one.base, &small_variant(1));
    let r = c.delete(two.url(&format!("/v1/jobs/{queued}"))).send().unwrap();
    assert_eq!(r.status(), 200);
    assert_eq!(r.json::<Value>().unwrap()["status"], "cancelled");
    let r = c.delete(two.url(&format!("/v1/jobs/{slow}"))).send().unwrap();
    assert_eq!(r.status(), 202);
    assert_eq!(r.json::<Value>().unwrap()["cancel_requested"], true);
    let done = wait_for(
        &c,
        &one.url(&format!("/v1/jobs/{slow}")),
        Duration::from_secs(60),
        terminal,
    );
    assert_eq!(done["status"], "cancelled", "{done}");
    assert_eq!(done["error"]["code"], "cancelled");
    assert!(
        done["error"]["message"].as_str().unwrap().contains("cancelled during"),
        "{done}"
    );
    // the worker is idle now: the cancelled queued job stays cancelled, never run
    std::thread::sleep(Duration::from_millis(300));
    let store = Db::open(&db);
    let q = store.get(&queued);
    assert_eq!((q.status, q.attempts), (Status::Cancelled, 0), "{q:?}");
    assert!(store.runs(&queued).is_empty());
    let view = get_json(&c, &one.url(&format!("/v1/jobs/{queued}")));
    assert_eq!((&view["status"], &view["attempts"]), (&json!("cancelled"), &json!(0)));
    let runs = store.runs(&slow);
    assert_eq!(runs.len(), 1, "{runs:?}");
    assert_eq!(runs[0].worker, "node-w/w0");
    assert_eq!(runs[0].outcome.as_deref(), Some("cancelled"));
    assert_eq!(store.result_count(&slow), 0);
    assert!(worker.terminate());
    assert!(one.terminate());
    assert!(two.terminate());
}

fn the_fine_model_cache_is_shared_by_worker_processes(backend: Backend) {
    let dir = TempDir::new("scale-cache");
    let db = fresh_database(backend, dir.path());
    let api = Process::start(&db, &["--role", "api"]);
    let c = client();
    let store = Db::open(&db);
    assert_eq!(store.cache_len(), 0);

    let a = Process::worker(&db, &worker_args("node-a", &[]));
    let first = submit(&c, &api.base, &small_job());
    store.wait_terminal(std::slice::from_ref(&first), Duration::from_secs(60));
    assert!(a.terminate());
    assert_eq!(store.cache_len(), 1);

    let b = Process::worker(&db, &worker_args("node-b", &[]));
    let second = submit(&c, &api.base, &small_job());
    store.wait_terminal(std::slice::from_ref(&second), Duration::from_secs(60));
    for (id, worker) in [(&first, "node-a/w0"), (&second, "node-b/w0")] {
        let runs = store.runs(id);
        assert_eq!(runs.len(), 1, "{runs:?}");
        assert_eq!(runs[0].worker, worker);
        assert_eq!(runs[0].outcome.as_deref(), Some("succeeded"));
    }
    let (_, one) = result_of(&c, &api.base, &first);
    let (_, two) = result_of(&c, &api.base, &second);
    assert_eq!(one["diagnostics"]["cache_hit"], false);
    assert_eq!(two["diagnostics"]["cache_hit"], true);
    assert_eq!(one["diagnostics"]["cache_key"], two["diagnostics"]["cache_key"]);
    assert_eq!(
        comparable(one),
        comparable(two),
        "the cached fine model gives the same result"
    );
    assert_eq!(store.cache_len(), 1);
    assert!(b.terminate());
    assert!(api.terminate());
}

/// The database cache keeps the most recently used entries within its bound.
fn the_shared_fine_cache_evicts_the_least_recently_used(backend: Backend) {
    let dir = TempDir::new("scale-lru");
    let db = fresh_database(backend, dir.path());
    let Db { rt, store } = Db::open(&db);
    rt.block_on(async {
        let entry = |c: char| c.to_string().repeat(1000);
        let pause = || tokio::time::sleep(Duration::from_millis(5)); // distinct used_at
        assert_eq!(store.cache_put("a", &entry('a'), 2500).await.unwrap(), 0);
        pause().await;
        assert_eq!(store.cache_put("b", &entry('b'), 2500).await.unwrap(), 0);
        pause().await;
        // reading `a` makes `b` the least recently used
        assert_eq!(store.cache_get("a").await.unwrap(), Some(entry('a')));
        pause().await;
        assert_eq!(store.cache_put("c", &entry('c'), 2500).await.unwrap(), 1);
        assert!(store.cache_contains("a").await.unwrap());
        assert!(
            !store.cache_contains("b").await.unwrap(),
            "b was the least recently used"
        );
        assert!(store.cache_contains("c").await.unwrap());
        assert_eq!(store.cache_get("b").await.unwrap(), None);
        // the first writer wins: an existing key is not replaced
        store.cache_put("c", "other", 2500).await.unwrap();
        assert_eq!(store.cache_get("c").await.unwrap(), Some(entry('c')));
        // an entry larger than the whole bound is not stored, and evicts nothing
        pause().await;
        assert_eq!(store.cache_put("huge", &"h".repeat(3000), 2500).await.unwrap(), 0);
        assert!(!store.cache_contains("huge").await.unwrap());
        assert_eq!(store.cache_len().await.unwrap(), 2);
    });
}

fn writes_under_a_lost_lease_are_refused(backend: Backend) {
    let dir = TempDir::new("scale-fence");
    let db = fresh_database(backend, dir.path());
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let store = Store::open(&db).await.unwrap();
        let job = small_job().to_string();
        let insert = |id: &'static str| {
            let (store, job) = (store.clone(), job.clone());
            async move {
                let inserted = store.insert(id, &job, None, &[], 100).await.unwrap();
                assert!(matches!(inserted, Insert::Created(_)));
            }
        };
        let sleep_past = |ms: u64| tokio::time::sleep(Duration::from_millis(ms));

        // a claims under a 50 ms lease and stalls; the lease expires; b takes the job
        insert("j1").await;
        let a = store.claim("a", 50).await.unwrap().unwrap();
        assert_eq!((a.row.id.as_str(), a.row.attempts), ("j1", 1));
        assert!(store.claim("x", 50).await.unwrap().is_none(), "one job, one claim");
        sleep_past(120).await;
        let reaped = store.reap(3).await.unwrap();
        assert_eq!((reaped.requeued, reaped.failed, reaped.cancelled), (1, 0, 0));
        assert_eq!(store.get("j1").await.unwrap().unwrap().status, Status::Queued);
        let b = store.claim("b", 60_000).await.unwrap().unwrap();
        assert_eq!((b.row.id.as_str(), b.row.attempts), ("j1", 2));
        assert_ne!(a.lease, b.lease);
        assert_eq!(
            store.reap(3).await.unwrap(),
            Default::default(),
            "a live lease is not reaped"
        );
        assert_eq!(
            store
                .heartbeat("j1", &b.lease, 60_000, Some(("fem", 0.25)))
                .await
                .unwrap(),
            Some(false)
        );
        let before = store.get("j1").await.unwrap().unwrap();
        let runs_before = store.runs("j1").await.unwrap();

        // every write of a's run is refused and changes nothing
        assert_eq!(
            store
                .heartbeat("j1", &a.lease, 60_000, Some(("fit", 0.9)))
                .await
                .unwrap(),
            None
        );
        assert_eq!(store.heartbeat("j1", &a.lease, 60_000, None).await.unwrap(), None);
        assert!(!store.succeed("j1", &a.lease, "{\"from\":\"a\"}", "{}").await.unwrap());
        assert!(
            !store
                .finish("j1", &a.lease, Status::Failed, "fine_model", "from a")
                .await
                .unwrap()
        );
        assert!(
            !store
                .finish("j1", &a.lease, Status::Cancelled, "cancelled", "from a")
                .await
                .unwrap()
        );
        assert!(!store.requeue("j1", &a.lease).await.unwrap());
        let after = store.get("j1").await.unwrap().unwrap();
        assert_eq!(after.status, Status::Running);
        assert_eq!(after.worker.as_deref(), Some("b"));
        assert_eq!(after.attempts, 2);
        assert_eq!((after.stage.as_deref(), after.progress), (Some("fem"), 0.25));
        assert_eq!((after.error_code.as_deref(), after.finished_at), (None, None));
        assert_eq!(after.updated_at, before.updated_at);
        assert_eq!(store.result_count("j1").await.unwrap(), 0);
        let runs_after = store.runs("j1").await.unwrap();
        assert_eq!(
            format!("{runs_after:?}"),
            format!("{runs_before:?}"),
            "the runs are untouched"
        );

        // b's run stores its result once
        assert!(store.succeed("j1", &b.lease, "{\"from\":\"b\"}", "{}").await.unwrap());
        assert_eq!(store.result_count("j1").await.unwrap(), 1);
        assert!(!store.succeed("j1", &b.lease, "{\"again\":true}", "{}").await.unwrap());
        assert!(
            !store
                .finish("j1", &b.lease, Status::Failed, "fine_model", "late")
                .await
                .unwrap()
        );
        assert!(!store.requeue("j1", &b.lease).await.unwrap());
        assert_eq!(store.heartbeat("j1", &b.lease, 60_000, None).await.unwrap(), None);
        assert_eq!(store.result_count("j1").await.unwrap(), 1);
        assert_eq!(store.result("j1").await.unwrap().as_deref(), Some("{\"from\":\"b\"}"));
        let done = store.get("j1").await.unwrap().unwrap();
        assert_eq!(
            (done.status, done.attempts, done.error_code),
            (Status::Succeeded, 2, None)
        );
        let runs = store.runs("j1").await.unwrap();
        let summary: Vec<(i64, &str, Option<&str>)> = runs
            .iter()
            .map(|r| (r.attempt, r.worker.as_str(), r.outcome.as_deref()))
            .collect();
        assert_eq!(summary, [(1, "a", Some("lease_expired")), (2, "b", Some("succeeded"))]);
        assert!(runs.iter().all(|r| r.finished_at.is_some()));
        assert_eq!(
            (runs[0].lease.as_str(), runs[1].lease.as_str()),
            (a.lease.as_str(), b.lease.as_str())
        );

        // expired on its last allowed attempt: failed, not retried
        insert("j2").await;
        let c = store.claim("c", 50).await.unwrap().unwrap();
        assert_eq!(c.row.id, "j2");
        sleep_past(120).await;
        let reaped = store.reap(1).await.unwrap();
        assert_eq!((reaped.requeued, reaped.failed, reaped.cancelled), (0, 1, 0));
        let j2 = store.get("j2").await.unwrap().unwrap();
        assert_eq!(
            (j2.status, j2.error_code.as_deref()),
            (Status::Failed, Some("too_many_attempts"))
        );
        assert!(j2.error_message.as_deref().unwrap().contains("limit 1"), "{j2:?}");
        assert!(j2.finished_at.is_some());
        assert!(
            store.claim("c", 50).await.unwrap().is_none(),
            "a failed job is not claimed"
        );
        assert!(!store.succeed("j2", &c.lease, "{}", "{}").await.unwrap());
        assert_eq!(store.result_count("j2").await.unwrap(), 0);
        let runs = store.runs("j2").await.unwrap();
        assert_eq!(runs.len(), 1);
        assert_eq!(runs[0].outcome.as_deref(), Some("lease_expired"));

        // expired with a cancel requested: cancelled, not retried
        insert("j3").await;
        let d = store.claim("d", 50).await.unwrap().unwrap();
        assert_eq!(d.row.id, "j3");
        assert!(store.request_cancel("j3").await.unwrap());
        sleep_past(120).await;
        let reaped = store.reap(3).await.unwrap();
        assert_eq!((reaped.requeued, reaped.failed, reaped.cancelled), (0, 0, 1));
        let j3 = store.get("j3").await.unwrap().unwrap();
        assert_eq!(
            (j3.status, j3.error_code.as_deref()),
            (Status::Cancelled, Some("cancelled"))
        );
        assert!(j3.cancel_requested);
        assert!(store.claim("d", 50).await.unwrap().is_none());
        assert!(
            !store
                .finish("j3", &d.lease, Status::Failed, "fine_model", "late")
                .await
                .unwrap()
        );
        let runs = store.runs("j3").await.unwrap();
        assert_eq!(runs.len(), 1);
        assert_eq!(runs[0].outcome.as_deref(), Some("lease_expired"));
        // nothing left to reap
        assert_eq!(store.reap(3).await.unwrap(), Default::default());
        store.close().await;
    });
}

/// PostgreSQL only: LISTEN/NOTIFY wakes a worker in another process at
/// once (SQLite's nodes share one machine and poll).
#[test]
fn a_worker_on_another_node_starts_a_new_job_at_once_on_postgres() {
    if postgres_server().is_none() {
        return;
    }
    let dir = TempDir::new("scale-notify");
    let db = fresh_database(Backend::Postgres, dir.path());
    let api = Process::start(&db, &["--role", "api"]);
    // polling every 20 s: only the notification can bring the job in time
    let worker = Process::worker(&db, &worker_args("node-n", &["--poll-interval-ms", "20000"]));
    std::thread::sleep(Duration::from_millis(1500)); // past the worker's first look at the queue
    let c = client();
    let mut waits = Vec::new();
    for i in 0..3 {
        let id = submit(&c, &api.base, &small_variant(i));
        let done = wait_for(
            &c,
            &api.url(&format!("/v1/jobs/{id}")),
            Duration::from_secs(60),
            terminal,
        );
        assert_eq!(done["status"], "succeeded", "{done}");
        let row = Db::open(&db).get(&id);
        waits.push(row.started_at.unwrap() - row.created_at);
        std::thread::sleep(Duration::from_millis(300)); // idle again
    }
    assert!(
        waits.iter().all(|&ms| ms < 2000),
        "submission to start, ms: {waits:?} (the poll interval is 20 s)"
    );
    assert!(worker.terminate());
}

both_backends!(
    three_worker_processes_share_the_queue_and_run_each_job_once,
    a_worker_killed_mid_job_loses_it_to_another_worker_after_its_lease,
    two_api_nodes_answer_for_every_job,
    the_fine_model_cache_is_shared_by_worker_processes,
    writes_under_a_lost_lease_are_refused,
    the_shared_fine_cache_evicts_the_least_recently_used,
);

/// A database that cannot be reached stops a node at once with the reason
/// (not a pool timeout), and the password is not printed.
#[test]
fn an_unreachable_database_is_a_clear_error_at_start() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_homogenizer"))
        .args(["worker", "--database", "postgres://someone:s3cret@127.0.0.1:1/jobs"])
        .env("RUST_LOG", "warn")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("Connection refused"), "{stderr}");
    assert!(stderr.contains("postgres://someone:***@127.0.0.1:1/jobs"), "{stderr}");
    assert!(!stderr.contains("s3cret") && !String::from_utf8_lossy(&out.stdout).contains("s3cret"));
}
