//! The queue: claims under leases, heartbeats, fenced outcomes, reaping.
//!
//! A claim gives the job to one worker under a fresh lease token and an
//! expiry; the worker renews the expiry (heartbeat) while it runs. Every
//! write of a run names its lease: once the job was taken back (its lease
//! expired and a worker reaped it, whether or not another one claimed it
//! since), the old holder's writes match no row and are refused, so a job is
//! never run to completion by two workers and a result is written once. A job whose lease expired is reaped by
//! whichever worker polls next: queued again, or failed after
//! `max_attempts`, or cancelled if a cancel was requested.
//!
//! We claim with one statement of our own rather than a queue library
//! (apalis and the like): the job row already carries our states,
//! progress, cancellation, idempotency and result, and a library would
//! keep a second copy of the queue beside it. On PostgreSQL the claim's
//! `FOR UPDATE SKIP LOCKED` lets concurrent claimers pass each other; on
//! SQLite the single writer serialises them.
//!
//! Expiry compares the clocks of the nodes (unix milliseconds); they must
//! agree to well within the lease (NTP does).

use sqlx::Row;

use super::{JobRow, Status, Store, now_ms, row};

/// A claimed job: its row, the submitted job text, and the lease every
/// write of this run must present.
pub struct Claimed {
    pub row: JobRow,
    pub job: String,
    pub lease: String,
}

/// What a reaping pass did to jobs whose lease expired.
#[derive(Debug, Default, PartialEq, Eq)]
pub struct Recovery {
    pub requeued: u64,
    pub failed: u64,
    pub cancelled: u64,
}

impl Recovery {
    pub fn is_empty(&self) -> bool {
        self.requeued + self.failed + self.cancelled == 0
    }
}

/// One claim of a job, from the database's own record.
#[derive(Clone, Debug)]
pub struct Run {
    pub attempt: i64,
    pub worker: String,
    pub lease: String,
    pub started_at: i64,
    pub finished_at: Option<i64>,
    /// succeeded, failed, cancelled, requeued, lease_expired; None while it runs
    pub outcome: Option<String>,
}

macro_rules! claim_sql {
    ($lock:literal) => {
        concat!(
            "UPDATE jobs SET status = 'running', attempts = attempts + 1, started_at = $1, updated_at = $1, \
             stage = NULL, progress = 0, worker = $2, lease = $3, lease_expires_at = $4 \
             WHERE seq = (SELECT seq FROM jobs WHERE status = 'queued' ORDER BY seq LIMIT 1",
            $lock,
            ") RETURNING ",
            cols!(),
            ", job"
        )
    };
}

impl Store {
    /// Takes the oldest queued job for `worker` under a new lease of
    /// `lease_ms`, and records the run.
    pub async fn claim(&self, worker: &str, lease_ms: i64) -> Result<Option<Claimed>, sqlx::Error> {
        let now = now_ms();
        let lease = uuid::Uuid::new_v4().to_string();
        let sql = match self.backend {
            super::Backend::Postgres => claim_sql!(" FOR UPDATE SKIP LOCKED"),
            super::Backend::Sqlite => claim_sql!(""),
        };
        let mut tx = self.pool.begin().await?;
        let claimed = sqlx::query(sql)
            .bind(now)
            .bind(worker)
            .bind(&lease)
            .bind(now + lease_ms)
            .fetch_optional(&mut *tx)
            .await?;
        let Some(r) = claimed else {
            tx.rollback().await?;
            return Ok(None);
        };
        let (row, job) = (row(&r)?, r.try_get("job")?);
        sqlx::query("INSERT INTO job_runs (job_id, attempt, worker, lease, started_at) VALUES ($1, $2, $3, $4, $5)")
            .bind(&row.id)
            .bind(row.attempts)
            .bind(worker)
            .bind(&lease)
            .bind(now)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        Ok(Some(Claimed { row, job, lease }))
    }

    /// Renews the lease until `now + lease_ms`, writing the progress when
    /// given. `Ok(None)`: the lease is lost (the job was taken back or
    /// ended); `Ok(Some(cancel_requested))` otherwise.
    pub async fn heartbeat(
        &self,
        id: &str,
        lease: &str,
        lease_ms: i64,
        progress: Option<(&str, f64)>,
    ) -> Result<Option<bool>, sqlx::Error> {
        let now = now_ms();
        let r = sqlx::query(
            "UPDATE jobs SET lease_expires_at = $3, stage = COALESCE($4, stage), progress = COALESCE($5, progress), \
             updated_at = CASE WHEN $4 IS NULL THEN updated_at ELSE $6 END \
             WHERE id = $1 AND lease = $2 AND status = 'running' RETURNING cancel_requested",
        )
        .bind(id)
        .bind(lease)
        .bind(now + lease_ms)
        .bind(progress.map(|p| p.0))
        .bind(progress.map(|p| p.1))
        .bind(now)
        .fetch_optional(&self.pool)
        .await?;
        r.map(|r| r.try_get::<i64, _>("cancel_requested").map(|c| c != 0))
            .transpose()
    }

    /// Stores the result (in chunks) and marks the job succeeded, in one transaction;
    /// `false` (and nothing written) if `lease` no longer holds the job.
    pub async fn succeed(&self, id: &str, lease: &str, result: &str, timings: &str) -> Result<bool, sqlx::Error> {
        let now = now_ms();
        let mut tx = self.pool.begin().await?;
        let done = sqlx::query(
            "UPDATE jobs SET status = 'succeeded', progress = 1, timings = $3, finished_at = $4, updated_at = $4 \
             WHERE id = $1 AND lease = $2 AND status = 'running'",
        )
        .bind(id)
        .bind(lease)
        .bind(timings)
        .bind(now)
        .execute(&mut *tx)
        .await?;
        // only while the lease holds (else close_run rolls back); never
        // replaces a result
        if done.rows_affected() == 1 {
            super::results::write_result(&mut tx, id, result).await?;
        }
        close_run(tx, done.rows_affected(), lease, "succeeded", now).await
    }

    /// Ends a running job as failed or cancelled; `false` if `lease` no
    /// longer holds it.
    pub async fn finish(
        &self,
        id: &str,
        lease: &str,
        status: Status,
        code: &str,
        message: &str,
    ) -> Result<bool, sqlx::Error> {
        let now = now_ms();
        let mut tx = self.pool.begin().await?;
        let done = sqlx::query(
            "UPDATE jobs SET status = $3, error_code = $4, error_message = $5, finished_at = $6, updated_at = $6 \
             WHERE id = $1 AND lease = $2 AND status = 'running'",
        )
        .bind(id)
        .bind(lease)
        .bind(status.as_str())
        .bind(code)
        .bind(message)
        .bind(now)
        .execute(&mut *tx)
        .await?;
        close_run(tx, done.rows_affected(), lease, status.as_str(), now).await
    }

    /// A running job stopped by shutdown goes back to the queue; the
    /// interrupted run does not count as an attempt. `false` if `lease` no
    /// longer holds it.
    pub async fn requeue(&self, id: &str, lease: &str) -> Result<bool, sqlx::Error> {
        let now = now_ms();
        let mut tx = self.pool.begin().await?;
        let done = sqlx::query(
            "UPDATE jobs SET status = 'queued', attempts = CASE WHEN attempts > 0 THEN attempts - 1 ELSE 0 END, \
             stage = NULL, progress = 0, updated_at = $3 WHERE id = $1 AND lease = $2 AND status = 'running'",
        )
        .bind(id)
        .bind(lease)
        .bind(now)
        .execute(&mut *tx)
        .await?;
        let requeued = close_run(tx, done.rows_affected(), lease, "requeued", now).await?;
        if requeued {
            self.announce().await;
        }
        Ok(requeued)
    }

    /// Jobs whose lease expired (their worker died or lost the database):
    /// cancelled if a cancel was requested, failed after `max_attempts`
    /// runs, queued again otherwise. Their runs are recorded as
    /// `lease_expired`.
    pub async fn reap(&self, max_attempts: u32) -> Result<Recovery, sqlx::Error> {
        let now = now_ms();
        // the common case, nothing expired, is one indexed read (no write lock)
        let any = sqlx::query("SELECT 1 FROM jobs WHERE status = 'running' AND lease_expires_at < $1 LIMIT 1")
            .bind(now)
            .fetch_optional(&self.pool)
            .await?;
        if any.is_none() {
            return Ok(Recovery::default());
        }
        let mut tx = self.pool.begin().await?;
        if self.backend == super::Backend::Postgres {
            // lock the expired rows first: a late heartbeat of their worker then
            // waits for this transaction and finds its job taken back, instead of
            // renewing between our statements (SQLite's writer lock does this)
            sqlx::query("SELECT seq FROM jobs WHERE status = 'running' AND lease_expires_at < $1 FOR UPDATE")
                .bind(now)
                .fetch_all(&mut *tx)
                .await?;
        }
        sqlx::query(
            "UPDATE job_runs SET finished_at = $1, outcome = 'lease_expired' WHERE finished_at IS NULL AND lease IN \
             (SELECT lease FROM jobs WHERE status = 'running' AND lease_expires_at < $1)",
        )
        .bind(now)
        .execute(&mut *tx)
        .await?;
        let cancelled = sqlx::query(
            "UPDATE jobs SET status = 'cancelled', finished_at = $1, updated_at = $1, error_code = 'cancelled', \
             error_message = 'cancelled (its worker stopped while the job ran)' \
             WHERE status = 'running' AND lease_expires_at < $1 AND cancel_requested = 1",
        )
        .bind(now)
        .execute(&mut *tx)
        .await?
        .rows_affected();
        let failed = sqlx::query(
            "UPDATE jobs SET status = 'failed', finished_at = $1, updated_at = $1, error_code = 'too_many_attempts', \
             error_message = 'the worker running this job stopped (its lease expired) on each of its ' || attempts || \
             ' runs (limit ' || $3 || '); it is not retried' \
             WHERE status = 'running' AND lease_expires_at < $1 AND attempts >= $2",
        )
        .bind(now)
        .bind(max_attempts as i64)
        .bind(max_attempts.to_string())
        .execute(&mut *tx)
        .await?
        .rows_affected();
        let requeued = sqlx::query(
            "UPDATE jobs SET status = 'queued', stage = NULL, progress = 0, updated_at = $1 \
             WHERE status = 'running' AND lease_expires_at < $1",
        )
        .bind(now)
        .execute(&mut *tx)
        .await?
        .rows_affected();
        tx.commit().await?;
        if requeued > 0 {
            self.announce().await;
        }
        Ok(Recovery {
            requeued,
            failed,
            cancelled,
        })
    }

    /// Every claim of a job, oldest first.
    pub async fn runs(&self, id: &str) -> Result<Vec<Run>, sqlx::Error> {
        sqlx::query(
            "SELECT attempt, worker, lease, started_at, finished_at, outcome FROM job_runs WHERE job_id = $1 \
             ORDER BY seq",
        )
        .bind(id)
        .fetch_all(&self.pool)
        .await?
        .iter()
        .map(|r| {
            Ok(Run {
                attempt: r.try_get("attempt")?,
                worker: r.try_get("worker")?,
                lease: r.try_get("lease")?,
                started_at: r.try_get("started_at")?,
                finished_at: r.try_get("finished_at")?,
                outcome: r.try_get("outcome")?,
            })
        })
        .collect()
    }
}

/// The end of a fenced write: `updated` is how many job rows the write's
/// `... WHERE lease = $lease AND status = 'running'` matched. None: the
/// lease is lost, everything is rolled back, `false`. Else the run's outcome
/// is recorded and everything committed, `true`.
async fn close_run(
    mut tx: sqlx::Transaction<'_, sqlx::Any>,
    updated: u64,
    lease: &str,
    outcome: &str,
    now: i64,
) -> Result<bool, sqlx::Error> {
    if updated == 0 {
        tx.rollback().await?;
        return Ok(false);
    }
    sqlx::query("UPDATE job_runs SET finished_at = $2, outcome = $3 WHERE lease = $1")
        .bind(lease)
        .bind(now)
        .bind(outcome)
        .execute(&mut *tx)
        .await?;
    tx.commit().await?;
    Ok(true)
}
