//! The durable job store: SQLite through sqlx (WAL, migrations at start).
//! Every state change of a job is one statement or one transaction, so a
//! crash leaves each job in exactly one state.

use std::path::Path;
use std::str::FromStr;
use std::time::Duration;

use serde::Serialize;
use sqlx::Row;
use sqlx::sqlite::{
    SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteRow, SqliteSynchronous,
};

use crate::job::Problem;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    Queued,
    Running,
    Succeeded,
    Failed,
    Cancelled,
}

impl Status {
    pub const ALL: [Status; 5] = [
        Status::Queued,
        Status::Running,
        Status::Succeeded,
        Status::Failed,
        Status::Cancelled,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            Status::Queued => "queued",
            Status::Running => "running",
            Status::Succeeded => "succeeded",
            Status::Failed => "failed",
            Status::Cancelled => "cancelled",
        }
    }

    pub fn is_terminal(self) -> bool {
        matches!(self, Status::Succeeded | Status::Failed | Status::Cancelled)
    }
}

impl FromStr for Status {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Status::ALL.into_iter().find(|st| st.as_str() == s).ok_or_else(|| {
            format!("unknown status '{s}' (expected one of queued, running, succeeded, failed, cancelled)")
        })
    }
}

/// A job's row, less the submitted job text.
#[derive(Clone, Debug)]
pub struct JobRow {
    pub seq: i64,
    pub id: String,
    pub status: Status,
    pub stage: Option<String>,
    pub progress: f64,
    pub attempts: i64,
    pub cancel_requested: bool,
    pub error_code: Option<String>,
    pub error_message: Option<String>,
    pub warnings: Vec<Problem>,
    pub timings: Option<serde_json::Value>,
    pub created_at: i64,
    pub started_at: Option<i64>,
    pub finished_at: Option<i64>,
    pub updated_at: i64,
}

macro_rules! cols {
    () => {
        "seq, id, status, stage, progress, attempts, cancel_requested, error_code, error_message, warnings, timings, \
         created_at, started_at, finished_at, updated_at"
    };
}

fn row(r: &SqliteRow) -> Result<JobRow, sqlx::Error> {
    let status: String = r.try_get("status")?;
    let warnings: String = r.try_get("warnings")?;
    let timings: Option<String> = r.try_get("timings")?;
    #[derive(serde::Deserialize)]
    struct P {
        field: String,
        message: String,
    }
    let warnings: Vec<P> = serde_json::from_str(&warnings).unwrap_or_default();
    Ok(JobRow {
        seq: r.try_get("seq")?,
        id: r.try_get("id")?,
        status: status.parse().map_err(|e: String| sqlx::Error::Decode(e.into()))?,
        stage: r.try_get("stage")?,
        progress: r.try_get("progress")?,
        attempts: r.try_get("attempts")?,
        cancel_requested: r.try_get::<i64, _>("cancel_requested")? != 0,
        error_code: r.try_get("error_code")?,
        error_message: r.try_get("error_message")?,
        warnings: warnings
            .into_iter()
            .map(|p| Problem {
                field: p.field,
                message: p.message,
            })
            .collect(),
        timings: timings.and_then(|t| serde_json::from_str(&t).ok()),
        created_at: r.try_get("created_at")?,
        started_at: r.try_get("started_at")?,
        finished_at: r.try_get("finished_at")?,
        updated_at: r.try_get("updated_at")?,
    })
}

/// Unix milliseconds now.
pub fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as i64)
}

pub enum Insert {
    Created(JobRow),
    /// The idempotency key was used before: that job.
    Existing(JobRow),
    QueueFull,
}

/// What start-up recovery did to jobs a crash left running.
#[derive(Debug, Default)]
pub struct Recovery {
    pub requeued: u64,
    pub failed: u64,
    pub cancelled: u64,
}

#[derive(Clone)]
pub struct Store {
    pool: SqlitePool,
}

impl Store {
    /// Opens (creating if missing) the database and applies the migrations.
    pub async fn open(path: &Path) -> anyhow::Result<Self> {
        let options = SqliteConnectOptions::new()
            .filename(path)
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Full)
            .foreign_keys(true)
            .busy_timeout(Duration::from_secs(10));
        let pool = SqlitePoolOptions::new()
            .max_connections(8)
            .connect_with(options)
            .await
            .map_err(|e| anyhow::anyhow!("database {}: {e}", path.display()))?;
        sqlx::migrate!("./migrations")
            .run(&pool)
            .await
            .map_err(|e| anyhow::anyhow!("database {}: migrations: {e}", path.display()))?;
        Ok(Self { pool })
    }

    pub async fn close(&self) {
        self.pool.close().await;
    }

    pub async fn ping(&self) -> Result<(), sqlx::Error> {
        sqlx::query("SELECT 1").execute(&self.pool).await.map(|_| ())
    }

    /// Jobs a crash left running: cancelled if a cancel was requested, failed
    /// after `max_attempts` runs, queued again otherwise.
    pub async fn recover(&self, max_attempts: u32) -> Result<Recovery, sqlx::Error> {
        let now = now_ms();
        let mut tx = self.pool.begin().await?;
        let cancelled = sqlx::query(
            "UPDATE jobs SET status = 'cancelled', finished_at = ?1, updated_at = ?1, \
             error_code = 'cancelled', error_message = 'cancelled (the server stopped while the job ran)' \
             WHERE status = 'running' AND cancel_requested = 1",
        )
        .bind(now)
        .execute(&mut *tx)
        .await?
        .rows_affected();
        let failed = sqlx::query(
            "UPDATE jobs SET status = 'failed', finished_at = ?1, updated_at = ?1, error_code = 'too_many_attempts', \
             error_message = 'the server stopped while this job ran ' || attempts || ' times (limit ' || ?2 || '); \
             it is not retried' WHERE status = 'running' AND attempts >= ?2",
        )
        .bind(now)
        .bind(max_attempts as i64)
        .execute(&mut *tx)
        .await?
        .rows_affected();
        let requeued = sqlx::query(
            "UPDATE jobs SET status = 'queued', stage = NULL, progress = 0, updated_at = ?1 WHERE status = 'running'",
        )
        .bind(now)
        .execute(&mut *tx)
        .await?
        .rows_affected();
        tx.commit().await?;
        Ok(Recovery {
            requeued,
            failed,
            cancelled,
        })
    }

    /// Commits a new queued job unless the queue is full; a repeated
    /// idempotency key returns the job it created.
    pub async fn insert(
        &self,
        id: &str,
        job: &str,
        idempotency_key: Option<&str>,
        warnings: &[Problem],
        capacity: u32,
    ) -> Result<Insert, sqlx::Error> {
        if let Some(key) = idempotency_key
            && let Some(existing) = self.by_key(key).await?
        {
            return Ok(Insert::Existing(existing));
        }
        let now = now_ms();
        let warnings = serde_json::to_string(warnings).expect("problems serialise");
        let inserted = sqlx::query(
            "INSERT INTO jobs (id, status, job, idempotency_key, warnings, created_at, updated_at) \
             SELECT ?1, 'queued', ?2, ?3, ?4, ?5, ?5 WHERE (SELECT COUNT(*) FROM jobs WHERE status = 'queued') < ?6",
        )
        .bind(id)
        .bind(job)
        .bind(idempotency_key)
        .bind(warnings)
        .bind(now)
        .bind(capacity as i64)
        .execute(&self.pool)
        .await;
        match inserted {
            Ok(done) if done.rows_affected() == 0 => Ok(Insert::QueueFull),
            Ok(_) => Ok(Insert::Created(self.get(id).await?.ok_or(sqlx::Error::RowNotFound)?)),
            Err(e) if e.as_database_error().is_some_and(|d| d.is_unique_violation()) && idempotency_key.is_some() => {
                // a concurrent request with the same key won the race
                let key = idempotency_key.expect("checked");
                Ok(Insert::Existing(
                    self.by_key(key).await?.ok_or(sqlx::Error::RowNotFound)?,
                ))
            }
            Err(e) => Err(e),
        }
    }

    async fn by_key(&self, key: &str) -> Result<Option<JobRow>, sqlx::Error> {
        sqlx::query(concat!("SELECT ", cols!(), " FROM jobs WHERE idempotency_key = ?1"))
            .bind(key)
            .fetch_optional(&self.pool)
            .await?
            .as_ref()
            .map(row)
            .transpose()
    }

    pub async fn get(&self, id: &str) -> Result<Option<JobRow>, sqlx::Error> {
        sqlx::query(concat!("SELECT ", cols!(), " FROM jobs WHERE id = ?1"))
            .bind(id)
            .fetch_optional(&self.pool)
            .await?
            .as_ref()
            .map(row)
            .transpose()
    }

    /// Newest first, optionally of one status, with `seq < before`.
    pub async fn list(
        &self,
        status: Option<Status>,
        before: Option<i64>,
        limit: u32,
    ) -> Result<Vec<JobRow>, sqlx::Error> {
        sqlx::query(concat!(
            "SELECT ",
            cols!(),
            " FROM jobs WHERE (?1 IS NULL OR status = ?1) AND (?2 IS NULL OR seq < ?2) ORDER BY seq DESC LIMIT ?3"
        ))
        .bind(status.map(Status::as_str))
        .bind(before)
        .bind(limit as i64)
        .fetch_all(&self.pool)
        .await?
        .iter()
        .map(row)
        .collect()
    }

    /// Takes the oldest queued job: (row, job text).
    pub async fn claim(&self) -> Result<Option<(JobRow, String)>, sqlx::Error> {
        let claimed = sqlx::query(concat!(
            "UPDATE jobs SET status = 'running', attempts = attempts + 1, started_at = ?1, updated_at = ?1, \
             stage = NULL, progress = 0 \
             WHERE seq = (SELECT seq FROM jobs WHERE status = 'queued' ORDER BY seq LIMIT 1) RETURNING ",
            cols!(),
            ", job"
        ))
        .bind(now_ms())
        .fetch_optional(&self.pool)
        .await?;
        match claimed {
            None => Ok(None),
            Some(r) => Ok(Some((row(&r)?, r.try_get("job")?))),
        }
    }

    pub async fn progress(&self, id: &str, stage: &str, progress: f64) -> Result<(), sqlx::Error> {
        sqlx::query("UPDATE jobs SET stage = ?2, progress = ?3, updated_at = ?4 WHERE id = ?1 AND status = 'running'")
            .bind(id)
            .bind(stage)
            .bind(progress)
            .bind(now_ms())
            .execute(&self.pool)
            .await
            .map(|_| ())
    }

    /// Stores the result and marks the job succeeded, in one transaction.
    pub async fn succeed(&self, id: &str, result: &str, timings: &str) -> Result<(), sqlx::Error> {
        let now = now_ms();
        let mut tx = self.pool.begin().await?;
        sqlx::query("INSERT OR REPLACE INTO results (job_id, result) VALUES (?1, ?2)")
            .bind(id)
            .bind(result)
            .execute(&mut *tx)
            .await?;
        sqlx::query(
            "UPDATE jobs SET status = 'succeeded', progress = 1, timings = ?2, finished_at = ?3, updated_at = ?3 \
             WHERE id = ?1",
        )
        .bind(id)
        .bind(timings)
        .bind(now)
        .execute(&mut *tx)
        .await?;
        tx.commit().await
    }

    /// Ends a running job as failed or cancelled.
    pub async fn finish(&self, id: &str, status: Status, code: &str, message: &str) -> Result<(), sqlx::Error> {
        sqlx::query(
            "UPDATE jobs SET status = ?2, error_code = ?3, error_message = ?4, finished_at = ?5, updated_at = ?5 \
             WHERE id = ?1",
        )
        .bind(id)
        .bind(status.as_str())
        .bind(code)
        .bind(message)
        .bind(now_ms())
        .execute(&self.pool)
        .await
        .map(|_| ())
    }

    /// A running job stopped by shutdown goes back to the queue; the
    /// interrupted run does not count as an attempt.
    pub async fn requeue(&self, id: &str) -> Result<(), sqlx::Error> {
        sqlx::query(
            "UPDATE jobs SET status = 'queued', attempts = MAX(attempts - 1, 0), stage = NULL, progress = 0, \
             updated_at = ?2 WHERE id = ?1 AND status = 'running'",
        )
        .bind(id)
        .bind(now_ms())
        .execute(&self.pool)
        .await
        .map(|_| ())
    }

    /// Cancels a queued job; false if it was not queued.
    pub async fn cancel_queued(&self, id: &str) -> Result<bool, sqlx::Error> {
        let now = now_ms();
        let done = sqlx::query(
            "UPDATE jobs SET status = 'cancelled', cancel_requested = 1, error_code = 'cancelled', \
             error_message = 'cancelled before it ran', finished_at = ?2, updated_at = ?2 \
             WHERE id = ?1 AND status = 'queued'",
        )
        .bind(id)
        .bind(now)
        .execute(&self.pool)
        .await?;
        Ok(done.rows_affected() == 1)
    }

    /// Records a cancel request of a running job; false if it was not running.
    pub async fn request_cancel(&self, id: &str) -> Result<bool, sqlx::Error> {
        let done =
            sqlx::query("UPDATE jobs SET cancel_requested = 1, updated_at = ?2 WHERE id = ?1 AND status = 'running'")
                .bind(id)
                .bind(now_ms())
                .execute(&self.pool)
                .await?;
        Ok(done.rows_affected() == 1)
    }

    pub async fn result(&self, id: &str) -> Result<Option<String>, sqlx::Error> {
        sqlx::query("SELECT result FROM results WHERE job_id = ?1")
            .bind(id)
            .fetch_optional(&self.pool)
            .await?
            .map(|r| r.try_get("result"))
            .transpose()
    }

    /// Jobs by status.
    pub async fn counts(&self) -> Result<Vec<(Status, i64)>, sqlx::Error> {
        let rows = sqlx::query("SELECT status, COUNT(*) AS n FROM jobs GROUP BY status")
            .fetch_all(&self.pool)
            .await?;
        let mut out: Vec<(Status, i64)> = Status::ALL.iter().map(|&s| (s, 0)).collect();
        for r in rows {
            let status: String = r.try_get("status")?;
            let n: i64 = r.try_get("n")?;
            if let Ok(s) = status.parse::<Status>()
                && let Some(slot) = out.iter_mut().find(|(st, _)| *st == s)
            {
                slot.1 = n;
            }
        }
        Ok(out)
    }
}
