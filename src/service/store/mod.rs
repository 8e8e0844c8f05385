//! The durable job store: one set of queries over sqlx's `Any` driver, on
//! SQLite (a file, the embedded default: WAL) or PostgreSQL (a `postgres://`
//! URL, for several nodes on one queue). Migrations per backend are applied
//! at start. Every state change of a job is one statement or one
//! transaction, so a crash leaves each job in exactly one state.
//!
//! - this file: opening, submissions and reads;
//! - [`queue`]: claims under leases, heartbeats, fenced outcomes, reaping;
//! - [`cache`]: the fine-model cache shared by all nodes;
//! - [`results`]: results in chunks, written by a run and streamed to a download.
//!
//! Placeholders are `$N` everywhere: PostgreSQL's syntax, which SQLite
//! (and sqlx's SQLite driver) accepts too.

use std::str::FromStr;
use std::time::Duration;

use serde::Serialize;
use sqlx::AnyPool;
use sqlx::any::{AnyConnectOptions, AnyPoolOptions, AnyRow};
use sqlx::{ConnectOptions, Executor, Row};

use crate::job::Problem;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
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
    /// The worker that holds (running) or last held the job.
    pub worker: Option<String>,
}

macro_rules! cols {
    () => {
        "seq, id, status, stage, progress, attempts, cancel_requested, error_code, error_message, warnings, timings, \
         created_at, started_at, finished_at, updated_at, worker"
    };
}

// after `cols!`: the submodules use it
mod cache;
mod queue;
mod results;

pub use queue::{Claimed, Recovery, Run};
pub use results::{RESULT_CHUNK_BYTES, StoredResult};

fn row(r: &AnyRow) -> Result<JobRow, sqlx::Error> {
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
        worker: r.try_get("worker")?,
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
    /// The idempotency key was used before, for the same job text: that job.
    Existing(JobRow),
    /// The idempotency key was used before for a different job text: that job.
    KeyReused(JobRow),
    QueueFull,
}

/// The PostgreSQL notification channel of newly queued jobs (see `service::wake`).
pub const QUEUE_CHANNEL: &str = "homogenizer_queue";

/// Which engine a [`Store`] runs on; the few statements that differ ask it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Backend {
    Sqlite,
    Postgres,
}

impl Backend {
    /// `postgres://` and `postgresql://` URLs are PostgreSQL; anything else
    /// (a path, or a `sqlite:` URL) is a SQLite file.
    pub fn of(database: &str) -> Self {
        if database.starts_with("postgres://") || database.starts_with("postgresql://") {
            Backend::Postgres
        } else {
            Backend::Sqlite
        }
    }
}

#[derive(Clone)]
pub struct Store {
    pool: AnyPool,
    backend: Backend,
}

/// The URL sqlx's `Any` driver connects to: a SQLite path becomes a
/// `sqlite://` URL with the file created if missing.
fn connect_options(database: &str) -> anyhow::Result<AnyConnectOptions> {
    let url = match Backend::of(database) {
        Backend::Postgres => database
            .parse()
            .map_err(|e| anyhow::anyhow!("not a PostgreSQL URL: {e}"))?,
        Backend::Sqlite if database.starts_with("sqlite:") => {
            let options: sqlx::sqlite::SqliteConnectOptions =
                database.parse().map_err(|e| anyhow::anyhow!("not a SQLite URL: {e}"))?;
            options.create_if_missing(true).to_url_lossy()
        }
        Backend::Sqlite => sqlx::sqlite::SqliteConnectOptions::new()
            .filename(database)
            .create_if_missing(true)
            .to_url_lossy(),
    };
    Ok(AnyConnectOptions::from_url(&url)?)
}

/// A database named in an error: a PostgreSQL URL without its password.
pub fn redacted(database: &str) -> String {
    match url::Url::parse(database) {
        Ok(mut url) if Backend::of(database) == Backend::Postgres => {
            if url.password().is_some() {
                let _ = url.set_password(Some("***"));
            }
            url.to_string()
        }
        _ => database.to_string(),
    }
}

impl Store {
    /// Connects to `database` (a SQLite path or a `postgres://` URL),
    /// creating a SQLite file if missing, and applies that backend's
    /// migrations (PostgreSQL: under sqlx's advisory lock, so nodes starting
    /// together migrate once).
    pub async fn open(database: &str) -> anyhow::Result<Self> {
        Self::open_with(database, 8).await
    }

    /// `open` with a pool of at most `connections` connections (opened on
    /// demand; PostgreSQL's `max_connections` bounds their sum over nodes).
    pub async fn open_with(database: &str, connections: u32) -> anyhow::Result<Self> {
        sqlx::any::install_default_drivers();
        let backend = Backend::of(database);
        let shown = redacted(database);
        let options = connect_options(database).map_err(|e| anyhow::anyhow!("database {shown}: {e}"))?;
        // one connection first: its error says why (refused, auth, no such
        // database), where the pool would only time out after retrying
        let probe = tokio::time::timeout(
            Duration::from_secs(30),
            <sqlx::AnyConnection as sqlx::Connection>::connect_with(&options),
        )
        .await
        .map_err(|_| anyhow::anyhow!("database {shown}: no answer within 30 s"))?
        .map_err(|e| anyhow::anyhow!("database {shown}: {e}"))?;
        let _ = sqlx::Connection::close(probe).await;
        let pool = AnyPoolOptions::new()
            .max_connections(connections.max(1))
            .acquire_timeout(Duration::from_secs(30))
            .after_connect(move |conn, _| {
                Box::pin(async move {
                    if backend == Backend::Sqlite {
                        // WAL: readers never block the writer; FULL: a commit survives power loss
                        for pragma in [
                            "PRAGMA journal_mode = WAL",
                            "PRAGMA synchronous = FULL",
                            "PRAGMA foreign_keys = ON",
                            "PRAGMA busy_timeout = 10000",
                        ] {
                            conn.execute(pragma).await?;
                        }
                    }
                    Ok(())
                })
            })
            .connect_with(options)
            .await
            .map_err(|e| anyhow::anyhow!("database {shown}: {e}"))?;
        // SQLite has no migration lock (sqlx locks PostgreSQL only): processes starting
        // together on a new file race, and a loser's migration fails on what the winner
        // created. Each such failure means another process applied that migration, so
        // trying again (at most once per migration, and a few more) converges.
        let mut tries = 0;
        let migrated = loop {
            let migrated = match backend {
                Backend::Sqlite => sqlx::migrate!("./migrations/sqlite").run(&pool).await,
                Backend::Postgres => sqlx::migrate!("./migrations/postgres").run(&pool).await,
            };
            match migrated {
                Err(_) if backend == Backend::Sqlite && tries < 5 => {
                    tries += 1;
                    tokio::time::sleep(Duration::from_millis(20 * tries)).await;
                }
                done => break done,
            }
        };
        migrated.map_err(|e| anyhow::anyhow!("database {shown}: migrations: {e}"))?;
        Ok(Self { pool, backend })
    }

    pub fn backend(&self) -> Backend {
        self.backend
    }

    pub async fn close(&self) {
        self.pool.close().await;
    }

    /// Tells idle workers on every node that a job is queued (PostgreSQL
    /// NOTIFY; nothing on SQLite). Best effort: workers also poll.
    pub async fn announce(&self) {
        if self.backend == Backend::Postgres
            && let Err(e) = sqlx::query("SELECT pg_notify($1, '')")
                .bind(QUEUE_CHANNEL)
                .execute(&self.pool)
                .await
        {
            tracing::warn!(error = %e, "cannot NOTIFY the workers; they will see the job at their next poll");
        }
    }

    pub async fn ping(&self) -> Result<(), sqlx::Error> {
        sqlx::query("SELECT 1").execute(&self.pool).await.map(|_| ())
    }

    /// Commits a new queued job unless the queue is full; a repeated
    /// idempotency key returns the job it created, or `KeyReused` when that
    /// job's text differs from `job`. (On PostgreSQL two
    /// concurrent submissions may both see the last free slot: the capacity
    /// is a bound on what one submitter sees, not a hard limit.)
    pub async fn insert(
        &self,
        id: &str,
        job: &str,
        idempotency_key: Option<&str>,
        warnings: &[Problem],
        capacity: u32,
    ) -> Result<Insert, sqlx::Error> {
        if let Some(key) = idempotency_key
            && let Some((existing, text)) = self.by_key(key).await?
        {
            return Ok(if text == job {
                Insert::Existing(existing)
            } else {
                Insert::KeyReused(existing)
            });
        }
        let now = now_ms();
        let warnings = serde_json::to_string(warnings).expect("problems serialise");
        let inserted = sqlx::query(
            "INSERT INTO jobs (id, status, job, idempotency_key, warnings, created_at, updated_at) \
             SELECT $1, 'queued', $2, $3, $4, $5, $5 WHERE (SELECT COUNT(*) FROM jobs WHERE status = 'queued') < $6",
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
                let (existing, text) = self.by_key(key).await?.ok_or(sqlx::Error::RowNotFound)?;
                Ok(if text == job {
                    Insert::Existing(existing)
                } else {
                    Insert::KeyReused(existing)
                })
            }
            Err(e) => Err(e),
        }
    }

    /// The job created with `key`, and its submitted text.
    async fn by_key(&self, key: &str) -> Result<Option<(JobRow, String)>, sqlx::Error> {
        sqlx::query(concat!(
            "SELECT ",
            cols!(),
            ", job FROM jobs WHERE idempotency_key = $1"
        ))
        .bind(key)
        .fetch_optional(&self.pool)
        .await?
        .map(|r| Ok((row(&r)?, r.try_get("job")?)))
        .transpose()
    }

    pub async fn get(&self, id: &str) -> Result<Option<JobRow>, sqlx::Error> {
        sqlx::query(concat!("SELECT ", cols!(), " FROM jobs WHERE id = $1"))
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
            " FROM jobs WHERE ($1 IS NULL OR status = $1) AND ($2 IS NULL OR seq < $2) ORDER BY seq DESC LIMIT $3"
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

    /// Cancels a queued job; false if it was not queued.
    pub async fn cancel_queued(&self, id: &str) -> Result<bool, sqlx::Error> {
        let done = sqlx::query(
            "UPDATE jobs SET status = 'cancelled', cancel_requested = 1, error_code = 'cancelled', \
             error_message = 'cancelled before it ran', finished_at = $2, updated_at = $2 \
             WHERE id = $1 AND status = 'queued'",
        )
        .bind(id)
        .bind(now_ms())
        .execute(&self.pool)
        .await?;
        Ok(done.rows_affected() == 1)
    }

    /// Records a cancel request of a running job; false if it was not
    /// running. The worker holding it, on whichever node, reads the request
    /// at its next heartbeat.
    pub async fn request_cancel(&self, id: &str) -> Result<bool, sqlx::Error> {
        let done =
            sqlx::query("UPDATE jobs SET cancel_requested = 1, updated_at = $2 WHERE id = $1 AND status = 'running'")
                .bind(id)
                .bind(now_ms())
                .execute(&self.pool)
                .await?;
        Ok(done.rows_affected() == 1)
    }

    /// How many results a job has (0 or 1: the schema and the fenced
    /// writes allow no more; tests check it).
    pub async fn result_count(&self, id: &str) -> Result<i64, sqlx::Error> {
        sqlx::query("SELECT COUNT(*) AS n FROM results WHERE job_id = $1")
            .bind(id)
            .fetch_one(&self.pool)
            .await?
            .try_get("n")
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
