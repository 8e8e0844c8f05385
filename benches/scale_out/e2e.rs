//! (a) End-to-end throughput: a fresh database per run, one API process, W
//! worker processes, N small jobs submitted over HTTP, the per-job times
//! from the database and the CPU each process used.

use std::time::{Duration, Instant};

use homogenizer::service::store::{Status, Store, now_ms};
use serde_json::Value;

use crate::args::Args;
use crate::cpu::{clk_tck, machine_cpu, postgres_cpu, postgres_delta, process_cpu, wait_quiet};
use crate::database::{drop_postgres, fresh_postgres};
use crate::procs::{Proc, start_api, start_worker};

pub struct E2e {
    pub workers: usize,
    pub jobs: usize,
    /// first submission to the last finished_at
    pub makespan_s: f64,
    pub submit_s: f64,
    pub jobs_per_s: f64,
    /// pipeline timings.total of each job
    pub job_s: Vec<f64>,
    /// started_at (claim) to finished_at (outcome stored), each job
    pub claim_to_finish_s: Vec<f64>,
    /// claim-to-finish less the pipeline's time: what the service adds per job
    pub overhead_s: Vec<f64>,
    /// jobs run by each worker process
    pub per_worker: Vec<usize>,
    /// first submission to the first claim (idle workers poll every --poll-interval-ms)
    pub first_pickup_s: f64,
    /// jobs / (last finish - first claim): throughput without the start-up
    pub steady_jobs_per_s: f64,
    /// a worker's outcome write to its next claim, each consecutive pair
    pub gap_ms: Vec<f64>,
    pub failed: usize,
    /// CPU seconds over the run (first submission to the last job seen
    /// terminal): the worker processes, the API process, PostgreSQL
    pub cpu_workers_s: f64,
    pub cpu_api_s: f64,
    pub cpu_postgres_s: f64,
    /// busy CPU seconds of the whole machine, and stolen by the hypervisor
    pub cpu_machine_s: f64,
    pub cpu_steal_s: f64,
    /// this benchmark's own CPU (HTTP client, polling)
    pub cpu_bench_s: f64,
    pub window_s: f64,
}

impl E2e {
    /// Cores that processes other than ours used during the run.
    pub fn others_cores(&self) -> f64 {
        (self.cpu_machine_s - self.cpu_workers_s - self.cpu_postgres_s - self.cpu_api_s - self.cpu_bench_s).max(0.0)
            / self.window_s
    }

    /// `v` per job that succeeded (at least one).
    pub fn per_job(&self, v: f64) -> f64 {
        v / (self.jobs - self.failed).max(1) as f64
    }
}

fn e2e_run(rt: &tokio::runtime::Runtime, server: &str, workers: usize, jobs: usize, job: &str, cache: &str) -> E2e {
    let database = rt.block_on(fresh_postgres(server, "e2e"));
    let (mut api, base) = start_api(&database, jobs + 10);
    let mut procs: Vec<Proc> = (0..workers).map(|i| start_worker(&database, i, cache)).collect();
    let store = rt.block_on(Store::open(&database)).expect("open the database");

    let c = homogenizer::service::client::blocking().build().unwrap();
    let pids: Vec<u32> = procs.iter().map(|p| p.child.id()).collect();
    let api_pid = api.child.id();
    let pg_port = crate::database::port(server);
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

/// Runs each `--workers` configuration `--repeats` times, printing a line a
/// run; a run disturbed by others' load is run again (`--retries`). Returns
/// the counted runs of each configuration and the jobs/s of its discarded ones.
pub fn measure(rt: &tokio::runtime::Runtime, server: &str, args: &Args, job: &str) -> (Vec<Vec<E2e>>, Vec<Vec<f64>>) {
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
            let run = e2e_run(rt, server, w, args.jobs, job, &args.cache);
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
    (rows, discards)
}
