//! Workers: claim the oldest queued job under a lease, run the pipeline on
//! a blocking thread inside a bounded rayon pool, renew the lease with
//! throttled progress writes (which also bring cancel requests made on any
//! node), store the outcome under the lease, publish events.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use tokio::task::JoinHandle;
use tracing::{Instrument, error, info, info_span, warn};

use super::events::JobEvent;
use super::store::{Claimed, Status};
use super::{AppState, CacheConfig, fine_cache};
use crate::job::load_job;
use crate::pipeline::{DirCache, FineCache, PipelineError, RunOptions};

/// What stops a running job: a user's DELETE, shutdown after the grace
/// period, or the loss of its lease (another worker owns the job now).
#[derive(Default)]
pub struct Flags {
    pub cancel: AtomicBool,
    pub abort: AtomicBool,
    pub lease_lost: AtomicBool,
    /// The run exceeded `--max-job-seconds`.
    pub timed_out: AtomicBool,
}

/// Flags of the jobs running in this process, by id. The lock is held only
/// for map operations, never across an await.
#[derive(Default)]
pub struct Running {
    map: Mutex<HashMap<String, Arc<Flags>>>,
}

impl Running {
    fn lock(&self) -> std::sync::MutexGuard<'_, HashMap<String, Arc<Flags>>> {
        self.map.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn insert(&self, id: &str) -> Arc<Flags> {
        let flags = Arc::new(Flags::default());
        self.lock().insert(id.to_string(), flags.clone());
        flags
    }

    fn remove(&self, id: &str) {
        self.lock().remove(id);
    }

    /// Sets the cancel flag of a running job; false if it does not run here.
    pub fn cancel(&self, id: &str) -> bool {
        match self.lock().get(id) {
            Some(flags) => {
                flags.cancel.store(true, Ordering::SeqCst);
                true
            }
            None => false,
        }
    }

    /// Stops every running job (shutdown): they are re-queued.
    pub fn abort_all(&self) -> usize {
        let map = self.lock();
        for flags in map.values() {
            flags.abort.store(true, Ordering::SeqCst);
        }
        map.len()
    }

    pub fn contains(&self, id: &str) -> bool {
        self.lock().contains_key(id)
    }

    pub fn len(&self) -> usize {
        self.lock().len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Starts `config.workers` workers, each with its own rayon pool.
pub fn spawn_all(state: &Arc<AppState>) -> anyhow::Result<Vec<JoinHandle<()>>> {
    let threads = state.config.threads_per_job();
    (0..state.config.workers)
        .map(|w| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .thread_name(move |i| format!("job-{w}-{i}"))
                .build()?;
            let state = state.clone();
            Ok(tokio::spawn(worker(w, state, Arc::new(pool))))
        })
        .collect()
}

async fn worker(index: u32, state: Arc<AppState>, pool: Arc<rayon::ThreadPool>) {
    let name = format!("{}/w{index}", state.node);
    let mut stop = state.stop.subscribe();
    let poll = Duration::from_millis(state.config.poll_interval_ms);
    let mut last_reap: Option<Instant> = None;
    info!(worker = %name, threads = pool.current_num_threads(), "worker started");
    loop {
        if *stop.borrow() {
            break;
        }
        // jobs of dead workers: looked for at most once per heartbeat period
        if last_reap.is_none_or(|t| t.elapsed() >= state.config.heartbeat()) {
            last_reap = Some(Instant::now());
            match state.store.reap(state.config.max_attempts).await {
                Ok(r) if !r.is_empty() => {
                    state.metrics.taken_back(&r);
                    warn!(
                        worker = %name,
                        requeued = r.requeued,
                        failed = r.failed,
                        cancelled = r.cancelled,
                        "took back jobs whose worker stopped (lease expired)"
                    )
                }
                Ok(_) => {}
                Err(e) => error!(worker = %name, error = %e, "cannot look for expired leases"),
            }
        }
        match state.store.claim(&name, state.config.lease_ms()).await {
            Ok(Some(claimed)) => {
                let span = info_span!("job", job_id = %claimed.row.id, attempt = claimed.row.attempts, worker = %name);
                run_one(&state, &pool, claimed).instrument(span).await;
            }
            Ok(None) => {
                tokio::select! {
                    _ = state.wake.notified() => {}
                    _ = stop.changed() => {}
                    _ = tokio::time::sleep(poll) => {}
                }
            }
            Err(e) => {
                error!(worker = %name, error = %e, "cannot take a job");
                tokio::time::sleep(Duration::from_secs(1)).await;
            }
        }
    }
    info!(worker = %name, "worker stopped");
}

/// What the run on its blocking thread hands back.
enum Ran {
    /// The result and its timings, as JSON.
    Done { result: String, timings: String },
    /// The pipeline's error (a stop at a cancel check included).
    Pipeline(PipelineError),
    /// A failure of the run itself (code, reason): the job does not load,
    /// the result is too large.
    Refused { code: &'static str, reason: String },
}

/// How a job's run ended: what the worker stores for it.
enum Outcome {
    /// Stored as the job's result.
    Succeeded { result: String, timings: String },
    /// The job failed: status `failed` with this error code and reason.
    Failed { code: &'static str, reason: String },
    /// A user's cancel stopped it: status `cancelled`.
    Cancelled { reason: String },
    /// Shutdown stopped it: back in the queue, to run again.
    Requeued,
    /// Another worker owns the job now: this run writes nothing.
    LeaseLost,
}

/// What the progress callback shares with the async side.
struct Live {
    stage: String,
    progress: f64,
    stage_started: Instant,
    last_publish: Instant,
    dirty: bool,
}

impl Live {
    fn new() -> Mutex<Live> {
        Mutex::new(Live {
            stage: String::new(),
            progress: 0.0,
            stage_started: Instant::now(),
            last_publish: Instant::now() - PUBLISH_INTERVAL,
            dirty: false,
        })
    }
}

fn lock(live: &Mutex<Live>) -> std::sync::MutexGuard<'_, Live> {
    live.lock().unwrap_or_else(|p| p.into_inner())
}

/// Least time between two published progress events of one job.
const PUBLISH_INTERVAL: Duration = Duration::from_millis(50);

/// Runs one claimed job: the pipeline on a blocking thread, the lease
/// renewed meanwhile, then its outcome stored and announced.
async fn run_one(state: &Arc<AppState>, pool: &Arc<rayon::ThreadPool>, claimed: Claimed) {
    let Claimed { row, job: text, lease } = claimed;
    let id = row.id.clone();
    info!("job started");
    state.events.publish(JobEvent::Status { id: id.clone() });
    let flags = state.running.insert(&id);
    // a DELETE between the claim and the line above only reached the database
    let requested = row.cancel_requested || matches!(state.store.get(&id).await, Ok(Some(r)) if r.cancel_requested);
    if requested {
        flags.cancel.store(true, Ordering::SeqCst);
    }
    let live = Arc::new(Live::new());
    let cache = job_cache(state);
    let handle = {
        let (state, pool, flags, live, id) = (state.clone(), pool.clone(), flags.clone(), live.clone(), id.clone());
        let span = tracing::Span::current();
        tokio::task::spawn_blocking(move || {
            let _entered = span.enter();
            run_blocking(&state, &pool, &flags, &live, &id, &text, cache)
        })
    };
    let started = Instant::now();
    let joined = supervise(state, &id, &lease, &flags, &live, handle, started).await;
    state.running.remove(&id);
    let outcome = outcome(state, &flags, joined, started);
    let stored = match outcome {
        Outcome::LeaseLost => {
            state.metrics.lease_lost();
            state.events.publish(JobEvent::Status { id });
            return;
        }
        outcome => store(state, &id, &lease, outcome).await,
    };
    match stored {
        Ok(true) => {}
        // another worker holds the job now: its run decides the outcome
        Ok(false) => {
            state.metrics.lease_lost();
            warn!("lease lost before the outcome was stored; this run's outcome is discarded")
        }
        // the row stays 'running' until its lease expires; then it is run again
        Err(e) => error!(error = %e, "cannot store the job's outcome"),
    }
    state.events.publish(JobEvent::Status { id });
}

/// The configured fine-model cache.
fn job_cache(state: &AppState) -> Option<Box<dyn FineCache + Send>> {
    match &state.config.cache {
        CacheConfig::Database => Some(Box::new(fine_cache::DbCache::new(
            state.store.clone(),
            state.config.cache_max_bytes(),
        ))),
        CacheConfig::Dir(dir) => Some(Box::new(DirCache::new(dir))),
        CacheConfig::None => None,
    }
}

/// The run on its blocking thread: the stored job through the intake, the
/// pipeline (planned, with `method.target`) in this worker's pool, progress
/// into `live`, the flags as its cancel check; the result serialised within
/// `--max-result-mb`.
fn run_blocking(
    state: &AppState,
    pool: &rayon::ThreadPool,
    flags: &Flags,
    live: &Mutex<Live>,
    id: &str,
    text: &str,
    cache: Option<Box<dyn FineCache + Send>>,
) -> Ran {
    // the intake of the submission and the CLI: imports mesh files given as text
    let job = match load_job(text) {
        Ok(job) => job,
        Err(e) => {
            return Ran::Refused {
                code: "invalid_job",
                reason: format!("the stored job does not load: {e}"),
            };
        }
    };
    let slow_stage = &state.config.test_slow_stage;
    let progress = |stage: &str, fraction: f64| report_progress(state, live, id, stage, fraction);
    let cancelled = || {
        if let Some(slow) = slow_stage
            && lock(live).stage == slow.stage
        {
            std::thread::sleep(slow.per_poll);
        }
        flags.cancel.load(Ordering::SeqCst)
            || flags.abort.load(Ordering::SeqCst)
            || flags.timed_out.load(Ordering::SeqCst)
    };
    let options = RunOptions {
        cache: cache.as_deref().map(|c| c as &dyn FineCache),
        progress: Some(&progress),
        cancel: Some(&cancelled),
    };
    // with method.target: the planner's cheapest configuration meeting it
    let max_elements = state.config.max_elements;
    let result = pool.install(|| crate::accuracy::plan::run_job(&job, &options, max_elements));
    {
        let l = lock(live);
        if !l.stage.is_empty() {
            state.metrics.stage(&l.stage, l.stage_started.elapsed().as_secs_f64());
        }
    }
    let r = match result {
        Ok(r) => r,
        Err(e) => return Ran::Pipeline(e),
    };
    let result = serde_json::to_string(&r).expect("results serialise");
    let max_result = state.config.max_result_bytes();
    if result.len() as u64 > max_result {
        return Ran::Refused {
            code: "result_too_large",
            reason: format!(
                "the result has {} bytes; this server stores results of at most {max_result} bytes (--max-result-mb): use a coarser mesh",
                result.len()
            ),
        };
    }
    let timings = serde_json::to_string(&r.timings_s).expect("timings serialise");
    Ran::Done { result, timings }
}

/// The pipeline's progress callback: the stage's time into the metrics at
/// each change, a progress event at most every [`PUBLISH_INTERVAL`] (and at
/// each change and at 100 %), the latest value for the next lease renewal.
fn report_progress(state: &AppState, live: &Mutex<Live>, id: &str, stage: &str, fraction: f64) {
    let mut l = lock(live);
    let changed = l.stage != stage;
    if changed {
        if !l.stage.is_empty() {
            state.metrics.stage(&l.stage, l.stage_started.elapsed().as_secs_f64());
        }
        l.stage = stage.to_string();
        l.stage_started = Instant::now();
    }
    l.progress = fraction.clamp(0.0, 1.0);
    l.dirty = true;
    if changed || l.progress >= 1.0 || l.last_publish.elapsed() >= PUBLISH_INTERVAL {
        l.last_publish = Instant::now();
        state.events.publish(JobEvent::Progress {
            id: id.to_string(),
            stage: l.stage.clone(),
            progress: l.progress,
        });
    }
}

/// Waits for the run, renewing its lease meanwhile: with each throttled
/// progress write, or a bare heartbeat when one is due. Sets the flags
/// that stop the run: `timed_out` past `--max-job-seconds`, `cancel` on a
/// request read from the database, `lease_lost` (and `abort`) when the
/// lease is gone or has not been renewed for 90 % of its length.
async fn supervise(
    state: &AppState,
    id: &str,
    lease: &str,
    flags: &Flags,
    live: &Mutex<Live>,
    handle: JoinHandle<Ran>,
    started: Instant,
) -> Result<Ran, tokio::task::JoinError> {
    let max_run = state.config.max_job_seconds.map(Duration::from_secs_f64);
    tokio::pin!(handle);
    let tick_every = Duration::from_millis(state.config.progress_interval_ms.max(10)).min(state.config.heartbeat());
    let mut tick = tokio::time::interval(tick_every);
    // when the last renewal that succeeded was sent: the lease holds until
    // at least then + lease on the database's side
    let mut renewed = Instant::now();
    // self-fencing: without a renewal for most of the lease, another worker
    // may soon own the job; stop before that (clocks agreeing, per the store)
    let give_up = Duration::from_secs_f64(state.config.lease_seconds * 0.9);
    loop {
        tokio::select! {
            done = &mut handle => return done,
            _ = tick.tick() => {
                let snapshot = {
                    let mut l = lock(live);
                    let s = (l.dirty && !l.stage.is_empty()).then(|| (l.stage.clone(), l.progress));
                    l.dirty = false;
                    s
                };
                if flags.lease_lost.load(Ordering::SeqCst) {
                    continue;
                }
                if max_run.is_some_and(|m| started.elapsed() > m) && !flags.timed_out.swap(true, Ordering::SeqCst) {
                    warn!(seconds = started.elapsed().as_secs_f64(), "the run exceeded --max-job-seconds: stopping it");
                }
                if renewed.elapsed() > give_up {
                    warn!(seconds = renewed.elapsed().as_secs_f64(), "no lease renewal for 90 % of the lease: stopping this run without writing");
                    flags.lease_lost.store(true, Ordering::SeqCst);
                    flags.abort.store(true, Ordering::SeqCst);
                    continue;
                }
                // a progress write renews the lease too; without one, a bare heartbeat when due
                if snapshot.is_none() && renewed.elapsed() < state.config.heartbeat() {
                    continue;
                }
                let progress = snapshot.as_ref().map(|(s, p)| (s.as_str(), *p));
                let sent = Instant::now();
                match state.store.heartbeat(id, lease, state.config.lease_ms(), progress).await {
                    Ok(Some(cancel_requested)) => {
                        renewed = sent;
                        if cancel_requested && !flags.cancel.swap(true, Ordering::SeqCst) {
                            info!("cancel requested (read from the database)");
                        }
                    }
                    Ok(None) => {
                        warn!("lease lost: the job was taken back; stopping this run without writing");
                        flags.lease_lost.store(true, Ordering::SeqCst);
                        flags.abort.store(true, Ordering::SeqCst);
                    }
                    Err(e) => warn!(error = %e, "cannot renew the lease"),
                }
            }
        }
    }
}

/// The outcome of a finished run (logged): a lost lease first; a stop at
/// a cancel check is a time limit, a shutdown (re-queued) or a user's
/// cancel, by the flag that caused it; the pipeline's errors by kind.
fn outcome(state: &AppState, flags: &Flags, joined: Result<Ran, tokio::task::JoinError>, started: Instant) -> Outcome {
    if flags.lease_lost.load(Ordering::SeqCst) {
        return Outcome::LeaseLost;
    }
    let e = match joined {
        Ok(Ran::Done { result, timings }) => return Outcome::Succeeded { result, timings },
        Ok(Ran::Pipeline(e)) => e,
        Ok(Ran::Refused { code, reason }) => {
            error!(error = %reason, code, "job failed");
            return Outcome::Failed { code, reason };
        }
        Err(join) => {
            let reason = format!("internal error: the pipeline panicked ({join})");
            error!(error = %reason, "job failed");
            return Outcome::Failed {
                code: "internal",
                reason,
            };
        }
    };
    if let PipelineError::Cancelled { stage } = &e {
        if flags.timed_out.load(Ordering::SeqCst) {
            let limit = state.config.max_job_seconds.unwrap_or_default();
            let reason = format!(
                "the run exceeded this server's limit of {limit} s (--max-job-seconds); stopped after {:.1} s during {stage}",
                started.elapsed().as_secs_f64()
            );
            info!(error = %reason, "job failed");
            return Outcome::Failed {
                code: "time_limit",
                reason,
            };
        }
        if flags.abort.load(Ordering::SeqCst) && !flags.cancel.load(Ordering::SeqCst) {
            info!(stage, "job stopped by shutdown; re-queued");
            return Outcome::Requeued;
        }
    }
    let (status, code) = match &e {
        PipelineError::Cancelled { .. } => (Status::Cancelled, "cancelled"),
        PipelineError::Fem(_) => (Status::Failed, "fine_model"),
        // a band with no mode (or too many) is the job's fault: it names the field
        PipelineError::Modal(m) if m.is_input() => (Status::Failed, "invalid_job"),
        PipelineError::Modal(_) => (Status::Failed, "modal_analysis"),
        PipelineError::Homogenize(_) => (Status::Failed, "homogenization"),
        PipelineError::Correction(_) => (Status::Failed, "correction"),
        PipelineError::Plan(_) => (Status::Failed, "homogenization"),
    };
    let reason = e.to_string();
    info!(status = status.as_str(), code, error = %reason, "job ended");
    match status {
        Status::Cancelled => Outcome::Cancelled { reason },
        _ => Outcome::Failed { code, reason },
    }
}

/// Stores an outcome under the job's lease (counted in the metrics first,
/// so that /metrics is never behind the database); false where the lease
/// was lost meanwhile.
async fn store(state: &AppState, id: &str, lease: &str, outcome: Outcome) -> Result<bool, sqlx::Error> {
    match outcome {
        Outcome::Succeeded { result, timings } => {
            // a result the database then refuses counts as a failure too
            state.metrics.finished(Status::Succeeded, None);
            match state.store.succeed(id, lease, &result, &timings).await {
                Ok(stored) => {
                    if stored {
                        info!("job succeeded");
                    }
                    Ok(stored)
                }
                // the run is done and would only fail the same way again: the
                // job fails now, with the reason, instead of running again
                // once its lease expires
                Err(e) => {
                    let message = format!("the run succeeded but its result could not be stored: {e}");
                    error!(error = %message, "job failed");
                    state.metrics.finished(Status::Failed, Some("result_not_stored"));
                    state
                        .store
                        .finish(id, lease, Status::Failed, "result_not_stored", &message)
                        .await
                }
            }
        }
        Outcome::Failed { code, reason } => {
            state.metrics.finished(Status::Failed, Some(code));
            state.store.finish(id, lease, Status::Failed, code, &reason).await
        }
        Outcome::Cancelled { reason } => {
            state.metrics.finished(Status::Cancelled, None);
            state
                .store
                .finish(id, lease, Status::Cancelled, "cancelled", &reason)
                .await
        }
        Outcome::Requeued => state.store.requeue(id, lease).await,
        Outcome::LeaseLost => Ok(false),
    }
}
