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

/// A run's outcome on its blocking thread: the result and timings JSON,
/// or the pipeline's error; outside, a failure of the run itself (code,
/// message): the job does not load, the result is too large.
type RunOutcome = Result<Result<(String, String), PipelineError>, (&'static str, String)>;

/// What the progress callback shares with the async side.
struct Live {
    stage: String,
    progress: f64,
    stage_started: Instant,
    last_publish: Instant,
    dirty: bool,
}

/// Least time between two published progress events of one job.
const PUBLISH_INTERVAL: Duration = Duration::from_millis(50);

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
    let live = Arc::new(Mutex::new(Live {
        stage: String::new(),
        progress: 0.0,
        stage_started: Instant::now(),
        last_publish: Instant::now() - PUBLISH_INTERVAL,
        dirty: false,
    }));
    let cache: Option<Box<dyn FineCache + Send>> = match &state.config.cache {
        CacheConfig::Database => Some(Box::new(fine_cache::DbCache::new(
            state.store.clone(),
            state.config.cache_max_bytes(),
        ))),
        CacheConfig::Dir(dir) => Some(Box::new(DirCache::new(dir))),
        CacheConfig::None => None,
    };
    let handle = {
        let (state, pool, flags, live, id) = (state.clone(), pool.clone(), flags.clone(), live.clone(), id.clone());
        let span = tracing::Span::current();
        let max_result = state.config.max_result_bytes();
        let slow_stage = state.config.test_slow_stage.clone();
        tokio::task::spawn_blocking(move || -> RunOutcome {
            let _entered = span.enter();
            // the intake of the submission and the CLI: imports mesh files given as text
            let job = load_job(&text).map_err(|e| ("invalid_job", format!("the stored job does not load: {e}")))?;
            let progress = |stage: &str, fraction: f64| {
                let mut l = live.lock().unwrap_or_else(|p| p.into_inner());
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
                        id: id.clone(),
                        stage: l.stage.clone(),
                        progress: l.progress,
                    });
                }
            };
            let cancelled = || {
                if let Some(slow) = &slow_stage
                    && live.lock().unwrap_or_else(|p| p.into_inner()).stage == slow.stage
                {
                    std::thread::sleep(slow.per_poll);
                }
                flags.cancel.load(Ordering::SeqCst)
                    || flags.abort.load(Ordering::SeqCst)
                    || flags.timed_out.load(Ordering::SeqCst)
            };
            let cache = cache.as_deref().map(|c| c as &dyn FineCache);
            let options = RunOptions {
                cache,
                progress: Some(&progress),
                cancel: Some(&cancelled),
            };
            // with method.target: the planner's cheapest configuration meeting it
            let max_elements = state.config.max_elements;
            let result = pool.install(|| crate::accuracy::plan::run_job(&job, &options, max_elements));
            let l = live.lock().unwrap_or_else(|p| p.into_inner());
            if !l.stage.is_empty() {
                state.metrics.stage(&l.stage, l.stage_started.elapsed().as_secs_f64());
            }
            match result {
                Ok(r) => {
                    let text = serde_json::to_string(&r).expect("results serialise");
                    if text.len() as u64 > max_result {
                        return Err((
                            "result_too_large",
                            format!(
                                "the result has {} bytes; this server stores results of at most {max_result} bytes (--max-result-mb): use a coarser mesh",
                                text.len()
                            ),
                        ));
                    }
                    let timings = serde_json::to_string(&r.timings_s).expect("timings serialise");
                    Ok(Ok((text, timings)))
                }
                Err(e) => Ok(Err(e)),
            }
        })
    };
    let started = Instant::now();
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
    let outcome = loop {
        tokio::select! {
            done = &mut handle => break done,
            _ = tick.tick() => {
                let snapshot = {
                    let mut l = live.lock().unwrap_or_else(|p| p.into_inner());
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
                match state.store.heartbeat(&id, &lease, state.config.lease_ms(), progress).await {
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
    };
    state.running.remove(&id);
    if flags.lease_lost.load(Ordering::SeqCst) {
        state.metrics.lease_lost();
        state.events.publish(JobEvent::Status { id });
        return;
    }
    let stored = match outcome {
        Ok(Ok(Ok((result, timings)))) => {
            // counted before the write, so that /metrics is never behind the database
            // (a result the database then refuses counts as a failure too)
            state.metrics.finished(Status::Succeeded, None);
            match state.store.succeed(&id, &lease, &result, &timings).await {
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
                        .finish(&id, &lease, Status::Failed, "result_not_stored", &message)
                        .await
                }
            }
        }
        Ok(Ok(Err(PipelineError::Cancelled { stage }))) if flags.timed_out.load(Ordering::SeqCst) => {
            let limit = state.config.max_job_seconds.unwrap_or_default();
            let message = format!(
                "the run exceeded this server's limit of {limit} s (--max-job-seconds); stopped after {:.1} s during {stage}",
                started.elapsed().as_secs_f64()
            );
            info!(error = %message, "job failed");
            state.metrics.finished(Status::Failed, Some("time_limit"));
            state
                .store
                .finish(&id, &lease, Status::Failed, "time_limit", &message)
                .await
        }
        Ok(Ok(Err(PipelineError::Cancelled { stage })))
            if flags.abort.load(Ordering::SeqCst) && !flags.cancel.load(Ordering::SeqCst) =>
        {
            info!(stage, "job stopped by shutdown; re-queued");
            state.store.requeue(&id, &lease).await
        }
        Ok(Ok(Err(e))) => {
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
            let message = e.to_string();
            info!(status = status.as_str(), code, error = %message, "job ended");
            state
                .metrics
                .finished(status, (status == Status::Failed).then_some(code));
            state.store.finish(&id, &lease, status, code, &message).await
        }
        Ok(Err((code, message))) => {
            error!(error = %message, code, "job failed");
            state.metrics.finished(Status::Failed, Some(code));
            state.store.finish(&id, &lease, Status::Failed, code, &message).await
        }
        Err(join) => {
            let message = format!("internal error: the pipeline panicked ({join})");
            error!(error = %message, "job failed");
            state.metrics.finished(Status::Failed, Some("internal"));
            state
                .store
                .finish(&id, &lease, Status::Failed, "internal", &message)
                .await
        }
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
