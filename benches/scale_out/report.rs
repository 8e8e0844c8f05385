//! The tables and the JSON report of both parts: (a) throughput, CPU and
//! the throughput model per number of workers, (b) claim rates per backend,
//! result and number of claimers.

use serde_json::{Value, json};

use crate::claims::Measured;
use crate::cpu::cores;
use crate::e2e::E2e;
use crate::stats::{dist, mean, median, q, sorted};

/// Prints (a)'s tables from the counted runs of each configuration (`rows`)
/// and the jobs/s of the discarded ones; sets `report["model"]` and
/// `report["e2e"]`.
pub fn e2e(rows: &[Vec<E2e>], discards: &[Vec<f64>], cache: &str, report: &mut Value) {
    let mut json_rows = throughput(rows, discards);
    cpu(rows, &mut json_rows);
    model(rows, &mut json_rows, report);
    report["e2e"] = json!({ "cache": cache, "rows": json_rows });
}

/// Throughput and per-job times, a row per configuration; returns the JSON rows.
fn throughput(rows: &[Vec<E2e>], discards: &[Vec<f64>]) -> Vec<Value> {
    println!(
        "\n| workers | jobs/s (median) | jobs/s (runs) | jobs/s from first claim (median) | makespan s (median) | job s mean / p50 / p90 / max | claim->finish s p50 / p90 | in-job overhead ms p50 / p90 | between jobs ms p50 / p90 |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    let base = rows.first().map(|r| median(r.iter().map(|x| x.jobs_per_s).collect()));
    let mut json_rows = Vec::new();
    for runs in rows {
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
    json_rows
}

/// CPU per job of each process, a row per configuration.
fn cpu(rows: &[Vec<E2e>], json_rows: &mut [Value]) {
    println!(
        "\nCPU over each run (first submission to the last job seen finished), medians of the repeats; \
         {cores} cores; others = every other process on the machine (other tenants):\n\n| workers | machine busy (cores) | workers CPU s/job | PostgreSQL CPU ms/job | API CPU ms/job | benchmark client ms/job | others (cores) | steal (cores) |",
        cores = cores()
    );
    println!("|---|---|---|---|---|---|---|---|");
    for (runs, row) in rows.iter().zip(json_rows) {
        let med = |f: &dyn Fn(&E2e) -> f64| median(runs.iter().map(f).collect());
        let busy = med(&|x| x.cpu_machine_s / x.window_s);
        let workers_s = med(&|x| x.per_job(x.cpu_workers_s));
        let pg_ms = med(&|x| x.per_job(x.cpu_postgres_s)) * 1e3;
        let api_ms = med(&|x| x.per_job(x.cpu_api_s)) * 1e3;
        let bench_ms = med(&|x| x.per_job(x.cpu_bench_s)) * 1e3;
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
}

/// The throughput model from the first configuration's numbers.
fn model(rows: &[Vec<E2e>], json_rows: &mut [Value], report: &mut Value) {
    // the model from the first configuration's numbers: each worker
    // finishes a job every (claim-to-finish + between-jobs) seconds,
    // and the machine's cores cap the sum by CPU seconds per job
    let cores = cores() as f64;
    if let Some(first) = rows.first() {
        let c2f: Vec<f64> = first.iter().flat_map(|x| x.claim_to_finish_s.clone()).collect();
        let gap: Vec<f64> = first.iter().flat_map(|x| x.gap_ms.clone()).collect();
        let cycle = mean(&c2f) + if gap.is_empty() { 0.0 } else { mean(&gap) / 1e3 };
        let cpu = first
            .iter()
            .map(|x| x.per_job(x.cpu_workers_s + x.cpu_postgres_s + x.cpu_api_s))
            .sum::<f64>()
            / first.len() as f64;
        println!(
            "\nmodel from the W={} runs: a worker's cycle (claim to finish + between jobs, means) {cycle:.3} s; \
             CPU per job (workers + PostgreSQL + API) {cpu:.3} s; jobs/s = min(W / cycle, {cores} cores / CPU per job)\n\n\
             | workers | measured jobs/s (from first claim) | W / cycle | cores / CPU | model |\n|---|---|---|---|---|",
            first[0].workers
        );
        for (runs, row) in rows.iter().zip(json_rows) {
            let w = runs[0].workers as f64;
            let measured = median(runs.iter().map(|x| x.steady_jobs_per_s).collect());
            let (a, b) = (w / cycle, cores / cpu);
            println!("| {w} | {measured:.2} | {a:.2} | {b:.2} | {:.2} |", a.min(b));
            row["model_jobs_per_s"] = json!(a.min(b));
        }
        report["model"] = json!({ "cycle_s": cycle, "cpu_s_per_job": cpu, "cores": cores });
    }
}

/// Prints (b)'s tables; sets `report["claims"]`.
pub fn claims(m: Measured, report: &mut Value) {
    println!(
        "\n| backend | result | claimers | claim+succeed /s | claim ms p50 / p99 | succeed ms p50 / p99 | others (cores) |"
    );
    println!("|---|---|---|---|---|---|---|");
    let mut json_rows = Vec::new();
    for (r, load) in m.results.iter().zip(&m.others_load) {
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
    for (backend, v) in &m.other_ops {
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
    report["claims"] = json!({ "result_bytes": m.result_bytes, "rows": json_rows, "other_ops": m.other_ops });
}
