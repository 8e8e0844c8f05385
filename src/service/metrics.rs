//! `GET /metrics` in the Prometheus text format (0.0.4): queue depth and
//! jobs by status (from the database at scrape time), stage durations
//! (histogram), failures by code, finished jobs and HTTP requests (counters
//! since start).
//!
//! The metric types and the exposition are prometheus-client's (the
//! Prometheus project's Rust client), not `metrics` +
//! `metrics-exporter-prometheus`: those record into one global recorder per
//! process, while a test process runs several servers side by side, each
//! with its own numbers, and their exporter brings an HTTP listener and a
//! periodic upkeep we do not need. Here each [`super::AppState`] owns a
//! [`Registry`] value; recording is an atomic add (a read lock on a family's
//! map once the label set exists).
//!
//! Every label is bounded: job statuses and take-back outcomes are enums,
//! failure codes and stage names are the literals of the worker and the
//! pipeline, routes are the router's path templates (or `unmatched`) with a
//! standard method. No job id, path or client string becomes a label.

use std::sync::Mutex;

use prometheus_client::encoding::{EncodeLabelSet, EncodeLabelValue, LabelValueEncoder, prometheus_text};
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::Histogram;
use prometheus_client::registry::Registry;

use super::store::{Recovery, Status};

/// The content type of [`Metrics::render`]'s text.
pub const CONTENT_TYPE: &str = prometheus_text::CONTENT_TYPE;

/// Upper bounds of the stage-duration histogram, seconds.
const BUCKETS: [f64; 9] = [0.01, 0.05, 0.1, 0.5, 1.0, 5.0, 10.0, 60.0, 600.0];

impl EncodeLabelValue for Status {
    fn encode(&self, encoder: &mut LabelValueEncoder) -> Result<(), std::fmt::Error> {
        std::fmt::Write::write_str(encoder, self.as_str())
    }
}

/// What became of a job taken back from a dead worker.
#[derive(Clone, Copy, Debug, Hash, PartialEq, Eq)]
enum TakenBack {
    Requeued,
    Failed,
    Cancelled,
}

impl EncodeLabelValue for TakenBack {
    fn encode(&self, encoder: &mut LabelValueEncoder) -> Result<(), std::fmt::Error> {
        let label = match self {
            TakenBack::Requeued => "requeued",
            TakenBack::Failed => "failed",
            TakenBack::Cancelled => "cancelled",
        };
        std::fmt::Write::write_str(encoder, label)
    }
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct StatusLabel {
    status: Status,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct OutcomeLabel {
    outcome: TakenBack,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct CodeLabel {
    code: &'static str,
}

/// A pipeline stage's name: one of the pipeline's `progress` literals
/// (`fem`, `modes`, `fit`, ...), so few; a `String` because the progress
/// callback passes `&str`.
#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct StageLabel {
    stage: String,
}

/// `route` is "METHOD /path/{template}" (see the request-id middleware).
#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct RequestLabels {
    route: String,
    status: u16,
}

fn stage_histogram() -> Histogram {
    Histogram::new(BUCKETS)
}

/// The node's metrics; cloning a metric shares it with the registry.
pub struct Metrics {
    registry: Registry,
    queue_depth: Gauge,
    queue_capacity: Gauge,
    workers: Gauge,
    jobs: Family<StatusLabel, Gauge>,
    submissions: Counter,
    queue_full: Counter,
    finished: Family<StatusLabel, Counter>,
    taken_back: Family<OutcomeLabel, Counter>,
    lease_lost: Counter,
    failures: Family<CodeLabel, Counter>,
    stages: Family<StageLabel, Histogram, fn() -> Histogram>,
    requests: Family<RequestLabels, Counter>,
    /// Held from setting the scrape-time gauges to the end of encoding, so
    /// that two concurrent scrapes do not mix their database counts.
    scrape: Mutex<()>,
}

impl Default for Metrics {
    fn default() -> Self {
        let mut m = Metrics {
            registry: Registry::default(),
            queue_depth: Gauge::default(),
            queue_capacity: Gauge::default(),
            workers: Gauge::default(),
            jobs: Family::default(),
            submissions: Counter::default(),
            queue_full: Counter::default(),
            finished: Family::default(),
            taken_back: Family::default(),
            lease_lost: Counter::default(),
            failures: Family::default(),
            stages: Family::new_with_constructor(stage_histogram),
            requests: Family::default(),
            scrape: Mutex::new(()),
        };
        m.register();
        // every outcome is shown from the start, so that a rate() over it
        // sees the first take-back
        for outcome in [TakenBack::Requeued, TakenBack::Failed, TakenBack::Cancelled] {
            m.taken_back.get_or_create(&OutcomeLabel { outcome }).inc_by(0);
        }
        m
    }
}

impl Metrics {
    /// The families in exposition order; a counter's name gets `_total`
    /// from the encoder.
    fn register(&mut self) {
        let r = &mut self.registry;
        r.register(
            "homogenizer_queue_depth",
            "Jobs waiting in the queue",
            self.queue_depth.clone(),
        );
        r.register(
            "homogenizer_queue_capacity",
            "Queued jobs at most",
            self.queue_capacity.clone(),
        );
        r.register(
            "homogenizer_workers",
            "Jobs this process runs concurrently at most (0: an API-only node)",
            self.workers.clone(),
        );
        r.register("homogenizer_jobs", "Jobs in the database by status", self.jobs.clone());
        r.register(
            "homogenizer_submissions",
            "Jobs accepted since start",
            self.submissions.clone(),
        );
        r.register(
            "homogenizer_queue_full",
            "Submissions refused with 429 since start",
            self.queue_full.clone(),
        );
        r.register(
            "homogenizer_jobs_finished",
            "Runs ended since start, by status",
            self.finished.clone(),
        );
        r.register(
            "homogenizer_jobs_taken_back",
            "Jobs whose worker stopped (lease expired) that this process's workers took back, by what became of them",
            self.taken_back.clone(),
        );
        r.register(
            "homogenizer_lease_lost",
            "Runs of this process stopped because their lease was lost (nothing written)",
            self.lease_lost.clone(),
        );
        r.register(
            "homogenizer_job_failures",
            "Failed jobs since start, by error code",
            self.failures.clone(),
        );
        r.register(
            "homogenizer_stage_duration_seconds",
            "Wall time of pipeline stages",
            self.stages.clone(),
        );
        r.register(
            "homogenizer_http_requests",
            "HTTP requests since start, by route and status",
            self.requests.clone(),
        );
    }

    pub fn stage(&self, stage: &str, seconds: f64) {
        let label = StageLabel {
            stage: stage.to_string(),
        };
        self.stages.get_or_create(&label).observe(seconds);
    }

    pub fn finished(&self, status: Status, failure_code: Option<&'static str>) {
        self.finished.get_or_create(&StatusLabel { status }).inc();
        if let Some(code) = failure_code {
            self.failures.get_or_create(&CodeLabel { code }).inc();
        }
    }

    /// `route`: the method and the matched path template, never the raw path.
    pub fn request(&self, route: String, status: u16) {
        self.requests.get_or_create(&RequestLabels { route, status }).inc();
    }

    pub fn submitted(&self) {
        self.submissions.inc();
    }

    pub fn queue_full(&self) {
        self.queue_full.inc();
    }

    /// A reaping pass of this process took back jobs of dead workers.
    pub fn taken_back(&self, r: &Recovery) {
        for (outcome, n) in [
            (TakenBack::Requeued, r.requeued),
            (TakenBack::Failed, r.failed),
            (TakenBack::Cancelled, r.cancelled),
        ] {
            self.taken_back.get_or_create(&OutcomeLabel { outcome }).inc_by(n);
        }
    }

    /// A run of this process lost its lease (its outcome was not written).
    pub fn lease_lost(&self) {
        self.lease_lost.inc();
    }

    /// The exposition text; `counts` are jobs by status now.
    pub fn render(&self, counts: &[(Status, i64)], capacity: u32, workers: u32) -> String {
        let _scrape = self.scrape.lock().unwrap_or_else(|p| p.into_inner());
        let queued = counts.iter().find(|(s, _)| *s == Status::Queued).map_or(0, |c| c.1);
        self.queue_depth.set(queued);
        self.queue_capacity.set(i64::from(capacity));
        self.workers.set(i64::from(workers));
        for &(status, n) in counts {
            self.jobs.get_or_create(&StatusLabel { status }).set(n);
        }
        let mut out = String::new();
        // writing into a String cannot fail
        let _ = prometheus_text::encode(&mut out, &self.registry);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_exposition_has_cumulative_buckets_and_the_counts_of_this_scrape() {
        let m = Metrics::default();
        m.stage("fit", 0.02);
        m.stage("fit", 7.0);
        m.finished(Status::Failed, Some("fine_model"));
        m.request("GET /v1/jobs/{id}".into(), 404);
        m.render(&[(Status::Queued, 5)], 10, 2);
        let text = m.render(&[(Status::Queued, 3), (Status::Running, 1)], 10, 2);
        for line in [
            "# TYPE homogenizer_stage_duration_seconds histogram",
            "homogenizer_stage_duration_seconds_bucket{stage=\"fit\",le=\"0.01\"} 0",
            "homogenizer_stage_duration_seconds_bucket{stage=\"fit\",le=\"0.05\"} 1",
            "homogenizer_stage_duration_seconds_bucket{stage=\"fit\",le=\"5\"} 1",
            "homogenizer_stage_duration_seconds_bucket{stage=\"fit\",le=\"+Inf\"} 2",
            "homogenizer_stage_duration_seconds_count{stage=\"fit\"} 2",
            "homogenizer_queue_depth 3",
            "homogenizer_workers 2",
            "homogenizer_jobs{status=\"running\"} 1",
            "homogenizer_jobs_finished_total{status=\"failed\"} 1",
            "homogenizer_job_failures_total{code=\"fine_model\"} 1",
            "homogenizer_jobs_taken_back_total{outcome=\"requeued\"} 0",
            "# TYPE homogenizer_http_requests_total counter",
            "homogenizer_http_requests_total{route=\"GET /v1/jobs/{id}\",status=\"404\"} 1",
        ] {
            assert!(text.lines().any(|l| l == line), "no line {line:?} in\n{text}");
        }
        let sum = text
            .lines()
            .find_map(|l| l.strip_prefix("homogenizer_stage_duration_seconds_sum{stage=\"fit\"} "))
            .and_then(|v| v.parse::<f64>().ok())
            .expect("a sum line");
        assert!((sum - 7.02).abs() < 1e-12, "{sum}");
    }
}
