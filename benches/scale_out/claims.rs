//! (b) The database's own limit: `Store::claim` + `Store::succeed` from C
//! concurrent claimers on a queue of 2-byte jobs, on PostgreSQL and SQLite,
//! and the latency of the other statements a worker runs.

use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use homogenizer::job::Job;
use homogenizer::service::store::{Insert, Status, Store};
use serde_json::{Value, json};

use crate::args::Args;
use crate::cpu::{machine_cpu, postgres_cpu, postgres_delta, process_cpu, wait_quiet};
use crate::database::{drop_postgres, fresh_postgres};
use crate::stats::dist;

pub struct Claims {
    pub backend: &'static str,
    pub payload: &'static str,
    pub claimers: usize,
    pub jobs: usize,
    pub wall_s: f64,
    pub claim_ms: Vec<f64>,
    pub succeed_ms: Vec<f64>,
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

/// What (b) measured: the counted run of each backend, result and number of
/// claimers, others' load (cores) during each, and the other statements'
/// latencies by backend.
pub struct Measured {
    pub result_bytes: usize,
    pub results: Vec<Claims>,
    pub others_load: Vec<f64>,
    pub other_ops: serde_json::Map<String, Value>,
}

/// Runs every backend, result and `--claimers` count, printing a line a
/// run; a run disturbed by others' load is run again (`--retries`) and the
/// least disturbed one counts. `small` is the job whose real result is stored.
pub fn measure(rt: &tokio::runtime::Runtime, server: &str, args: &Args, small: &Job) -> Measured {
    // the result a small job really writes (the 702 coarse elements' fits: most of it)
    let small = homogenizer::job::ValidJob::new(small.clone()).expect("a valid job");
    let result = homogenizer::pipeline::run(&small, &Default::default()).expect("the small job runs");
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
    let pg_port = crate::database::port(server);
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
                        "postgres" => rt.block_on(fresh_postgres(server, "claims")),
                        _ => tmp.join(format!("claims-{n}.db")).to_string_lossy().into_owned(),
                    };
                    let before = (machine_cpu(), process_cpu(std::process::id()), postgres_cpu(pg_port));
                    let r = rt.block_on(claims_run((backend, payload), &database, c, rows, text.clone()));
                    let (m, me) = (machine_cpu(), process_cpu(std::process::id()));
                    let pg = postgres_delta(&before.2, &postgres_cpu(pg_port));
                    // includes filling the queue: others' share of the machine while this ran
                    let load = if m.1 > before.0.1 {
                        ((m.0 - before.0.0) - (me - before.1) - pg).max(0.0) / (m.1 - before.0.1)
                            * crate::cpu::cores() as f64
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
    Measured {
        result_bytes: result.len(),
        results,
        others_load,
        other_ops: others,
    }
}
