//! Issue 14: a DELETE or a SIGTERM takes effect inside every long stage,
//! not at the stage's end. The hidden `--test-slow-stage STAGE:MS` makes
//! each poll of the cancel flag during STAGE sleep, so a small job's stage
//! lasts seconds; a stage that polled only at its end would finish (or
//! pass the cancel on to the next stage) instead of stopping within 2 s.

mod service_common;

use std::time::{Duration, Instant};

use homogenizer::service::config::SlowStage;
use serde_json::Value;
use service_common::*;

/// The long stages and a sleep per poll that makes each last several
/// seconds on the small job (fem polls a handful of times, a Lanczos run
/// of 4 modes some tens, the fit once per field and element). Polls of the
/// small job (`every_long_stage_polls_the_cancel_flag_inside`, 2026-12-18):
/// fem 5, modes 97, derivatives 12, fit 716, correction 30, so the stages
/// last 3.0, 19, 4.8, 72 and 9 s here: a stage that saw the cancel only at
/// its end would take at least 2.7 s after the request (fem, the shortest),
/// more than `WITHIN`. The sleep itself is not interruptible: a stop waits
/// for the poll under way, up to one sleep, which is why none is over
/// 600 ms (fem's was 1000 ms: 0.77 s of its DELETE's 0.78 s on a loaded VM).
const STAGES: [(&str, u64); 5] = [
    ("fem", 600),
    ("modes", 200),
    ("derivatives", 400),
    ("fit", 100),
    ("correction", 300),
];

/// How long a stop may take once asked (issue 14: within 2 s). The margin
/// for a loaded CI machine, measured on the 2-core dev VM at load 8-12
/// (three other sessions' builds, three afl-fuzz and the 104k-tet cancel
/// bench beside it, 2026-12-18), both backends: a DELETE took 0.07-0.32 s
/// and a SIGTERM with its 0.5 s grace period 0.54-0.94 s to exit (with
/// fem's former 1000 ms per poll: up to 0.77 and 1.06 s). The bounds, 2 s
/// and 2.5 s, are over twice the worst seen, and still below the 2.7 s
/// that the shortest slowed stage would run on after the request.
const WITHIN: Duration = Duration::from_secs(2);

/// The numerics poll inside each long stage, not once at its end: the
/// number of polls per stage of the small job, counted by the cancel
/// callback (which never cancels). Before issue 14's change: fem 1,
/// derivatives 0; the slow-stage tests below rely on these counts.
#[test]
fn every_long_stage_polls_the_cancel_flag_inside() {
    use std::collections::BTreeMap;
    use std::sync::Mutex;
    let job: homogenizer::job::Job = serde_json::from_value(small_job()).unwrap();
    let stage = Mutex::new(String::new());
    let polls = Mutex::new(BTreeMap::<String, usize>::new());
    let progress = |s: &str, _: f64| *stage.lock().unwrap() = s.to_string();
    let cancelled = || {
        let s = stage.lock().unwrap().clone();
        *polls.lock().unwrap().entry(s).or_default() += 1;
        false
    };
    let options = homogenizer::pipeline::RunOptions {
        cache: None,
        progress: Some(&progress),
        cancel: Some(&cancelled),
    };
    let valid = homogenizer::job::ValidJob::new(job.clone()).unwrap();
    homogenizer::pipeline::run(&valid, &options).unwrap();
    let polls = polls.into_inner().unwrap();
    eprintln!("polls per stage: {polls:?}");
    let coarse_tets = 6 * job.coarse_grid.unwrap().cells.iter().product::<usize>();
    for (stage, least) in [
        ("fem", 5),
        ("modes", 10),
        ("derivatives", 5),
        ("fit", coarse_tets),
        ("correction", 3),
    ] {
        let n = polls.get(stage).copied().unwrap_or(0);
        assert!(n >= least, "{stage}: {n} polls, expected at least {least}: {polls:?}");
    }
}

fn slow(stage: &str, ms: u64) -> SlowStage {
    SlowStage {
        stage: stage.to_string(),
        per_poll: Duration::from_millis(ms),
    }
}

fn job_id(r: reqwest::blocking::Response) -> String {
    assert_eq!(r.status(), 202);
    r.json::<Value>().unwrap()["id"].as_str().unwrap().to_string()
}

/// Waits until the job is in `stage`, then a little longer (into the stage).
fn wait_in_stage(c: &reqwest::blocking::Client, url: &str, stage: &str) {
    wait_for(c, url, Duration::from_secs(60), |j| {
        assert!(!terminal(j), "the job ended before {stage}: {j}");
        j["stage"] == stage
    });
    std::thread::sleep(Duration::from_millis(300));
}

fn a_delete_takes_effect_within_2_s_in_every_stage(backend: Backend) {
    let c = client();
    for (stage, ms) in STAGES {
        let server = Server::start(backend, |cfg| {
            cfg.threads = Some(2);
            cfg.test_slow_stage = Some(slow(stage, ms));
        });
        let id = job_id(post_job(&c, &server.url("/v1/jobs"), &small_job()));
        let url = server.url(&format!("/v1/jobs/{id}"));
        wait_in_stage(&c, &url, stage);
        let asked = Instant::now();
        let r = c.delete(&url).send().unwrap();
        assert_eq!(r.status(), 202, "{}", r.text().unwrap());
        let done = wait_for(&c, &url, Duration::from_secs(60), terminal);
        let took = asked.elapsed();
        eprintln!("DELETE during {stage}: {took:?}");
        assert_eq!(done["status"], "cancelled", "{stage}: {done}");
        let message = done["error"]["message"].as_str().unwrap();
        assert!(message.contains(&format!("during {stage}")), "{stage}: {done}");
        assert!(took < WITHIN, "the cancel during {stage} took {took:?}");
        server.stop().unwrap();
    }
}

fn a_sigterm_takes_effect_within_the_grace_period_and_2_s_in_every_stage(backend: Backend) {
    let c = client();
    for (stage, ms) in STAGES {
        let dir = TempDir::new("sigterm");
        let database = fresh_database(backend, dir.path());
        let flag = format!("{stage}:{ms}");
        let server = Process::start(
            &database,
            &["--threads", "2", "--grace-period", "0.5", "--test-slow-stage", &flag],
        );
        let id = job_id(post_job(&c, &server.url("/v1/jobs"), &small_job()));
        let url = server.url(&format!("/v1/jobs/{id}"));
        wait_in_stage(&c, &url, stage);
        let asked = Instant::now();
        assert!(server.terminate(), "the server exited with a failure");
        let took = asked.elapsed();
        eprintln!("SIGTERM (grace 0.5 s) during {stage}: exit after {took:?}");
        assert!(
            took < WITHIN + Duration::from_millis(500),
            "the server took {took:?} to stop during {stage}"
        );
        // stopped by shutdown, not failed or cancelled: back in the queue
        let api = Process::start(&database, &["--role", "api"]);
        let job = get_json(&c, &api.url(&format!("/v1/jobs/{id}")));
        assert_eq!(job["status"], "queued", "{stage}: {job}");
    }
}

both_backends!(
    a_delete_takes_effect_within_2_s_in_every_stage,
    a_sigterm_takes_effect_within_the_grace_period_and_2_s_in_every_stage,
);
