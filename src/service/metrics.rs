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
        render_gauges(&mut out, counts, capacity, workers);
        self.with(|m| {
            render_counters(&mut out, m);
            render_stages(&mut out, &m.stages);
            family(
                &mut out,
                "homogenizer_http_requests_total",
                "counter",
                "HTTP requests since start, by route and status.",
            );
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

/// A metric family's `# HELP` and `# TYPE` lines.
fn family(out: &mut String, name: &str, kind: &str, help: &str) {
    let _ = writeln!(out, "# HELP {name} {help}");
    let _ = writeln!(out, "# TYPE {name} {kind}");
}

/// The gauges: queue depth and capacity, workers, jobs by status.
fn render_gauges(out: &mut String, counts: &[(Status, i64)], capacity: u32, workers: u32) {
    let queued = counts.iter().find(|(s, _)| *s == Status::Queued).map_or(0, |c| c.1);
    family(out, "homogenizer_queue_depth", "gauge", "Jobs waiting in the queue.");
    let _ = writeln!(out, "homogenizer_queue_depth {queued}");
    family(out, "homogenizer_queue_capacity", "gauge", "Queued jobs at most.");
    let _ = writeln!(out, "homogenizer_queue_capacity {capacity}");
    family(
        out,
        "homogenizer_workers",
        "gauge",
        "Jobs this process runs concurrently at most (0: an API-only node).",
    );
    let _ = writeln!(out, "homogenizer_workers {workers}");
    family(out, "homogenizer_jobs", "gauge", "Jobs in the database by status.");
    for (status, n) in counts {
        let _ = writeln!(out, "homogenizer_jobs{{status=\"{}\"}} {n}", status.as_str());
    }
}

/// The job counters since start: submissions, 429s, finished runs, jobs
/// taken back, lost leases, failures by code.
fn render_counters(out: &mut String, m: &Inner) {
    family(
        out,
        "homogenizer_submissions_total",
        "counter",
        "Jobs accepted since start.",
    );
    let _ = writeln!(out, "homogenizer_submissions_total {}", m.submissions);
    family(
        out,
        "homogenizer_queue_full_total",
        "counter",
        "Submissions refused with 429 since start.",
    );
    let _ = writeln!(out, "homogenizer_queue_full_total {}", m.rejected_full);
    family(
        out,
        "homogenizer_jobs_finished_total",
        "counter",
        "Runs ended since start, by status.",
    );
    for (status, n) in &m.finished {
        let _ = writeln!(out, "homogenizer_jobs_finished_total{{status=\"{status}\"}} {n}");
    }
    family(
        out,
        "homogenizer_jobs_taken_back_total",
        "counter",
        "Jobs whose worker stopped (lease expired) that this process's workers took back, by what became of them.",
    );
    for outcome in ["requeued", "failed", "cancelled"] {
        let n = m.taken_back.get(outcome).copied().unwrap_or(0);
        let _ = writeln!(out, "homogenizer_jobs_taken_back_total{{outcome=\"{outcome}\"}} {n}");
    }
    family(
        out,
        "homogenizer_lease_lost_total",
        "counter",
        "Runs of this process stopped because their lease was lost (nothing written).",
    );
    let _ = writeln!(out, "homogenizer_lease_lost_total {}", m.lease_lost);
    family(
        out,
        "homogenizer_job_failures_total",
        "counter",
        "Failed jobs since start, by error code.",
    );
    for (code, n) in &m.failures {
        let _ = writeln!(out, "homogenizer_job_failures_total{{code=\"{code}\"}} {n}");
    }
}

/// The stage-duration histogram: cumulative buckets, `+Inf`, sum, count.
fn render_stages(out: &mut String, stages: &BTreeMap<String, Histogram>) {
    family(
        out,
        "homogenizer_stage_duration_seconds",
        "histogram",
        "Wall time of pipeline stages.",
    );
    for (stage, h) in stages {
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
}
