//! Prometheus text exposition of `GET /metrics`: queue depth and jobs by
//! status (from the database at scrape time), stage durations (histogram),
//! failures by code, finished jobs and HTTP requests (counters since start).

use std::collections::BTreeMap;
use std::fmt::Write;
use std::sync::Mutex;

use super::store::Status;

/// Upper bounds of the stage-duration histogram, seconds.
const BUCKETS: [f64; 9] = [0.01, 0.05, 0.1, 0.5, 1.0, 5.0, 10.0, 60.0, 600.0];

#[derive(Default)]
struct Histogram {
    counts: [u64; BUCKETS.len()],
    count: u64,
    sum: f64,
}

#[derive(Default)]
struct Inner {
    stages: BTreeMap<String, Histogram>,
    failures: BTreeMap<String, u64>,
    finished: BTreeMap<&'static str, u64>,
    requests: BTreeMap<(String, u16), u64>,
    submissions: u64,
    rejected_full: u64,
    /// jobs this process's workers took back from dead workers, by outcome
    taken_back: BTreeMap<&'static str, u64>,
    lease_lost: u64,
}

/// Counters; the lock is never held across an await.
#[derive(Default)]
pub struct Metrics {
    inner: Mutex<Inner>,
}

impl Metrics {
    fn with<R>(&self, f: impl FnOnce(&mut Inner) -> R) -> R {
        let mut guard = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        f(&mut guard)
    }

    pub fn stage(&self, stage: &str, seconds: f64) {
        self.with(|m| {
            let h = m.stages.entry(stage.to_string()).or_default();
            for (slot, &bound) in h.counts.iter_mut().zip(&BUCKETS) {
                if seconds <= bound {
                    *slot += 1;
                }
            }
            h.count += 1;
            h.sum += seconds;
        });
    }

    pub fn finished(&self, status: Status, failure_code: Option<&str>) {
        self.with(|m| {
            *m.finished.entry(status.as_str()).or_default() += 1;
            if let Some(code) = failure_code {
                *m.failures.entry(code.to_string()).or_default() += 1;
            }
        });
    }

    pub fn request(&self, route: &str, status: u16) {
        self.with(|m| *m.requests.entry((route.to_string(), status)).or_default() += 1);
    }

    pub fn submitted(&self) {
        self.with(|m| m.submissions += 1);
    }

    pub fn queue_full(&self) {
        self.with(|m| m.rejected_full += 1);
    }

    /// A reaping pass of this process took back jobs of dead workers.
    pub fn taken_back(&self, r: &super::store::Recovery) {
        self.with(|m| {
            for (outcome, n) in [
                ("requeued", r.requeued),
                ("failed", r.failed),
                ("cancelled", r.cancelled),
            ] {
                *m.taken_back.entry(outcome).or_default() += n;
            }
        });
    }

    /// A run of this process lost its lease (its outcome was not written).
    pub fn lease_lost(&self) {
        self.with(|m| m.lease_lost += 1);
    }

    /// The exposition text; `counts` are jobs by status now.
    pub fn render(&self, counts: &[(Status, i64)], capacity: u32, workers: u32) -> String {
        let mut out = String::new();
        let queued = counts.iter().find(|(s, _)| *s == Status::Queued).map_or(0, |c| c.1);
        let _ = writeln!(out, "# HELP homogenizer_queue_depth Jobs waiting in the queue.");
        let _ = writeln!(out, "# TYPE homogenizer_queue_depth gauge");
        let _ = writeln!(out, "homogenizer_queue_depth {queued}");
        let _ = writeln!(out, "# HELP homogenizer_queue_capacity Queued jobs at most.");
        let _ = writeln!(out, "# TYPE homogenizer_queue_capacity gauge");
        let _ = writeln!(out, "homogenizer_queue_capacity {capacity}");
        let _ = writeln!(
            out,
            "# HELP homogenizer_workers Jobs this process runs concurrently at most (0: an API-only node)."
        );
        let _ = writeln!(out, "# TYPE homogenizer_workers gauge");
        let _ = writeln!(out, "homogenizer_workers {workers}");
        let _ = writeln!(out, "# HELP homogenizer_jobs Jobs in the database by status.");
        let _ = writeln!(out, "# TYPE homogenizer_jobs gauge");
        for (status, n) in counts {
            let _ = writeln!(out, "homogenizer_jobs{{status=\"{}\"}} {n}", status.as_str());
        }
        self.with(|m| {
            let _ = writeln!(out, "# HELP homogenizer_submissions_total Jobs accepted since start.");
            let _ = writeln!(out, "# TYPE homogenizer_submissions_total counter");
            let _ = writeln!(out, "homogenizer_submissions_total {}", m.submissions);
            let _ = writeln!(
                out,
                "# HELP homogenizer_queue_full_total Submissions refused with 429 since start."
            );
            let _ = writeln!(out, "# TYPE homogenizer_queue_full_total counter");
            let _ = writeln!(out, "homogenizer_queue_full_total {}", m.rejected_full);
            let _ = writeln!(
                out,
                "# HELP homogenizer_jobs_finished_total Runs ended since start, by status."
            );
            let _ = writeln!(out, "# TYPE homogenizer_jobs_finished_total counter");
            for (status, n) in &m.finished {
                let _ = writeln!(out, "homogenizer_jobs_finished_total{{status=\"{status}\"}} {n}");
            }
            let _ = writeln!(
                out,
                "# HELP homogenizer_jobs_taken_back_total Jobs whose worker stopped (lease expired) that this process's workers took back, by what became of them."
            );
            let _ = writeln!(out, "# TYPE homogenizer_jobs_taken_back_total counter");
            for outcome in ["requeued", "failed", "cancelled"] {
                let n = m.taken_back.get(outcome).copied().unwrap_or(0);
                let _ = writeln!(out, "homogenizer_jobs_taken_back_total{{outcome=\"{outcome}\"}} {n}");
            }
            let _ = writeln!(
                out,
                "# HELP homogenizer_lease_lost_total Runs of this process stopped because their lease was lost (nothing written)."
            );
            let _ = writeln!(out, "# TYPE homogenizer_lease_lost_total counter");
            let _ = writeln!(out, "homogenizer_lease_lost_total {}", m.lease_lost);
            let _ = writeln!(
                out,
                "# HELP homogenizer_job_failures_total Failed jobs since start, by error code."
            );
            let _ = writeln!(out, "# TYPE homogenizer_job_failures_total counter");
            for (code, n) in &m.failures {
                let _ = writeln!(out, "homogenizer_job_failures_total{{code=\"{code}\"}} {n}");
            }
            let _ = writeln!(
                out,
                "# HELP homogenizer_stage_duration_seconds Wall time of pipeline stages."
            );
            let _ = writeln!(out, "# TYPE homogenizer_stage_duration_seconds histogram");
            for (stage, h) in &m.stages {
                for (bound, n) in BUCKETS.iter().zip(h.counts) {
                    let _ = writeln!(
                        out,
                        "homogenizer_stage_duration_seconds_bucket{{stage=\"{stage}\",le=\"{bound}\"}} {n}"
                    );
                }
                let _ = writeln!(
                    out,
                    "homogenizer_stage_duration_seconds_bucket{{stage=\"{stage}\",le=\"+Inf\"}} {}",
                    h.count
                );
                let _ = writeln!(
                    out,
                    "homogenizer_stage_duration_seconds_sum{{stage=\"{stage}\"}} {}",
                    h.sum
                );
                let _ = writeln!(
                    out,
                    "homogenizer_stage_duration_seconds_count{{stage=\"{stage}\"}} {}",
                    h.count
                );
            }
            let _ = writeln!(
                out,
                "# HELP homogenizer_http_requests_total HTTP requests since start, by route and status."
            );
            let _ = writeln!(out, "# TYPE homogenizer_http_requests_total counter");
            for ((route, status), n) in &m.requests {
                let _ = writeln!(
                    out,
                    "homogenizer_http_requests_total{{route=\"{route}\",status=\"{status}\"}} {n}"
                );
            }
        });
        out
    }
}
