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

mod args;
mod claims;
mod cpu;
mod database;
mod e2e;
mod procs;
mod report;
mod stats;

use std::time::Duration;

use homogenizer::scenes::Scene;
use serde_json::json;

fn main() {
    let args = args::parse_args();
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
    let machine = cpu::machine();
    println!("scale_out on {machine}; PostgreSQL {}", database::url_host(&server));
    // others' load skews every number here: say how busy the machine was before we started
    let idle_busy = cpu::busy_cores(Duration::from_secs(1));
    let cores = cpu::cores();
    println!("before the benchmark: {idle_busy:.2} of {cores} cores busy (others' load)");
    if idle_busy > 0.2 {
        println!("WARNING: the machine is not idle: the numbers below include others' load");
    }
    let mut report = json!({ "bench": "scale_out", "machine": machine, "busy_cores_before": idle_busy });

    let mut small = Scene::BarSwing.job_with_fine_cells([2, 2, 6]);
    small.method.modes = 4;
    let job = serde_json::to_string(&small).unwrap();
    if args.e2e {
        let (rows, discards) = e2e::measure(&rt, &server, &args, &job);
        report::e2e(&rows, &discards, &args.cache, &mut report);
    }
    if args.claims {
        let measured = claims::measure(&rt, &server, &args, &small);
        report::claims(measured, &mut report);
    }
    println!("\n{report}");
}
