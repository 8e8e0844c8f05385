//! `homogenizer serve` configuration: every flag also reads an environment
//! variable (`HOMOGENIZER_*`), flags win.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

/// Configuration of the HTTP job service.
#[derive(clap::Args, Clone, Debug)]
pub struct ServeConfig {
    /// Address to listen on (port 0 picks a free port; the address is printed on stdout).
    #[arg(long, env = "HOMOGENIZER_BIND", default_value = "127.0.0.1:8080")]
    pub bind: SocketAddr,
    /// The job store: a SQLite file (created if missing, WAL mode), or a
    /// `postgres://user:password@host/db` URL that several API and worker
    /// nodes share. Migrations are applied at start.
    #[arg(long, env = "HOMOGENIZER_DATABASE", default_value = "homogenizer.db")]
    pub database: String,
    /// File holding the `--database` value (surrounding whitespace ignored): a container secret,
    /// so that a PostgreSQL password is in no command line and no environment.
    #[arg(long, env = "HOMOGENIZER_DATABASE_FILE", conflicts_with = "database")]
    pub database_file: Option<PathBuf>,
    /// PEM file of the certificate authorities that sign the PostgreSQL server's certificate
    /// (a managed database's CA bundle). It becomes the URL's `sslrootcert`, and a URL without an
    /// `sslmode` gets `sslmode=verify-full` (TLS, the certificate checked against this CA and the
    /// host name). Without it, `sslmode=verify-full` checks against the public web PKI roots and
    /// `sslmode=require` encrypts without checking the certificate.
    #[arg(long, env = "HOMOGENIZER_DATABASE_CA_FILE")]
    pub database_ca_file: Option<PathBuf>,
    /// Most database connections this process opens (on demand). On PostgreSQL the sum over all
    /// nodes, plus one LISTEN connection per worker node, must stay under the server's max_connections.
    #[arg(long, env = "HOMOGENIZER_DATABASE_CONNECTIONS", default_value_t = 8, value_parser = clap::value_parser!(u32).range(1..=1000))]
    pub database_connections: u32,
    /// What this process does: `all` (API and workers), `api` (HTTP only; workers elsewhere run the jobs),
    /// `worker` (workers only, no HTTP; what `homogenizer worker` runs).
    #[arg(long, env = "HOMOGENIZER_ROLE", value_enum, default_value_t = Role::All)]
    pub role: Role,
    /// `homogenizer worker` only: serve /healthz, /readyz and /metrics on this address (default: no HTTP).
    #[arg(long, env = "HOMOGENIZER_METRICS_BIND")]
    pub metrics_bind: Option<SocketAddr>,
    /// Jobs run concurrently by this process.
    #[arg(long, env = "HOMOGENIZER_WORKERS", default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=256))]
    pub workers: u32,
    /// Rayon threads per running job (default: the machine's cores divided by --workers, at least 1).
    #[arg(long, env = "HOMOGENIZER_THREADS", value_parser = clap::value_parser!(u32).range(1..=1024))]
    pub threads: Option<u32>,
    /// Bearer token every /v1 route requires (no token: no authentication).
    #[arg(
        long,
        env = "HOMOGENIZER_API_TOKEN",
        hide_env_values = true,
        conflicts_with = "api_token_file"
    )]
    pub api_token: Option<String>,
    /// File holding the bearer token (surrounding whitespace ignored).
    #[arg(long, env = "HOMOGENIZER_API_TOKEN_FILE")]
    pub api_token_file: Option<PathBuf>,
    /// Largest accepted request body, bytes (larger: 413).
    #[arg(long, env = "HOMOGENIZER_MAX_BODY_BYTES", default_value_t = 64 * 1024 * 1024)]
    pub max_body_bytes: usize,
    /// Largest accepted job: fine tets plus coarse tets (larger: 422).
    #[arg(long, env = "HOMOGENIZER_MAX_ELEMENTS", default_value_t = 2_000_000)]
    pub max_elements: usize,
    /// Largest result stored, MiB: a job whose result is estimated larger is refused at submission
    /// (422), one whose result turns out larger fails (`result_too_large`). Results are stored in
    /// chunks of 1 MiB, so the database's limit on one value (SQLite's 1e9 bytes) does not bound it.
    #[arg(long, env = "HOMOGENIZER_MAX_RESULT_MB", default_value_t = 512, value_parser = clap::value_parser!(u64).range(1..=1_000_000))]
    pub max_result_mb: u64,
    /// Largest estimated peak memory of one run, MiB: a job estimated larger (from its fine DOFs,
    /// the Cholesky factor's fill, modes, derivative pairs, coarse elements, result) is refused at
    /// submission (422, naming the estimate). Size it to the machine's memory divided by --workers.
    #[arg(long, env = "HOMOGENIZER_MAX_JOB_MEMORY_MB", default_value_t = 16384, value_parser = clap::value_parser!(u64).range(1..=100_000_000))]
    pub max_job_memory_mb: u64,
    /// Seconds a run may take (wall clock) before it is stopped and the job fails (`time_limit`);
    /// default: no limit.
    #[arg(long, env = "HOMOGENIZER_MAX_JOB_SECONDS", value_parser = parse_positive)]
    pub max_job_seconds: Option<f64>,
    /// Seconds a client has to send a request's headers, also the longest idle time of a kept-alive
    /// connection between requests; then the connection is closed.
    #[arg(long, env = "HOMOGENIZER_HEADER_TIMEOUT", default_value_t = 10.0, value_parser = parse_positive)]
    pub header_timeout: f64,
    /// Seconds a client has to send a request's body (more: 408).
    #[arg(long, env = "HOMOGENIZER_BODY_TIMEOUT", default_value_t = 60.0, value_parser = parse_positive)]
    pub body_timeout: f64,
    /// Open HTTP connections at most; further ones wait in the listen backlog until one closes.
    /// (The process raises its open-file limit to fit them where the system allows.)
    #[arg(long, env = "HOMOGENIZER_MAX_CONNECTIONS", default_value_t = 4096, value_parser = clap::value_parser!(u32).range(1..=1_000_000))]
    pub max_connections: u32,
    /// Queued jobs at most (more: 429 with Retry-After).
    #[arg(long, env = "HOMOGENIZER_QUEUE_CAPACITY", default_value_t = 100)]
    pub queue_capacity: u32,
    /// Fine-model cache (modes and modal derivatives by content hash): `database` (in the job store,
    /// shared by every node), `none`, or a directory (shared by the nodes that mount it).
    #[arg(long, env = "HOMOGENIZER_CACHE", default_value = "database", value_parser = parse_cache)]
    pub cache: CacheConfig,
    /// Largest size of the fine-model cache in the database, MiB (least recently used entries are evicted).
    #[arg(long, env = "HOMOGENIZER_CACHE_MAX_MB", default_value_t = 1024, value_parser = clap::value_parser!(u64).range(1..=1_000_000))]
    pub cache_max_mb: u64,
    /// Seconds a worker's lease on a running job lasts without a heartbeat; a job whose worker died is
    /// run again by another worker this long after its last heartbeat.
    #[arg(long, env = "HOMOGENIZER_LEASE_SECONDS", default_value_t = 30.0, value_parser = parse_lease)]
    pub lease_seconds: f64,
    /// Milliseconds an idle worker waits before it looks at the queue again (a submission to this
    /// process wakes its workers at once; other nodes' workers see it at their next look).
    #[arg(long, env = "HOMOGENIZER_POLL_INTERVAL_MS", default_value_t = 250, value_parser = clap::value_parser!(u64).range(1..=60_000))]
    pub poll_interval_ms: u64,
    /// This node's name in the database's record of which worker ran what (default: host name and process id).
    #[arg(long, env = "HOMOGENIZER_NODE_NAME")]
    pub node_name: Option<String>,
    /// Runs of a job interrupted by a crash (its lease expired) before it fails for good.
    #[arg(long, env = "HOMOGENIZER_MAX_ATTEMPTS", default_value_t = 3)]
    pub max_attempts: u32,
    /// Seconds running jobs get to finish at SIGTERM before they are stopped and re-queued.
    #[arg(long, env = "HOMOGENIZER_GRACE_PERIOD", default_value_t = 30.0)]
    pub grace_period: f64,
    /// Least milliseconds between two progress writes of a job to the database (each also renews
    /// the lease). Event streams of jobs running in the same process get progress every 50 ms
    /// regardless; other nodes see the database's copy.
    #[arg(long, env = "HOMOGENIZER_PROGRESS_INTERVAL_MS", default_value_t = 1000)]
    pub progress_interval_ms: u64,
    /// Tests only: `STAGE:MS` makes every poll of the cancel flag during STAGE (`fem`, `modes`,
    /// `derivatives`, `fit`, `correction`, ...) sleep MS milliseconds, so that a stage of a small
    /// job lasts as long as the test needs while its numerics stay the same.
    #[arg(long, hide = true, value_parser = parse_slow_stage)]
    pub test_slow_stage: Option<SlowStage>,
    /// Log lines as JSON (structured) instead of text.
    #[arg(long, env = "HOMOGENIZER_LOG_JSON", value_parser = clap::builder::FalseyValueParser::new())]
    pub log_json: bool,
}

/// What a process of the service does.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    All,
    Api,
    Worker,
}

impl Role {
    pub fn serves_http(self) -> bool {
        self != Role::Worker
    }

    pub fn runs_jobs(self) -> bool {
        self != Role::Api
    }
}

/// Where the workers keep the fine-model cache.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum CacheConfig {
    Database,
    None,
    Dir(PathBuf),
}

fn parse_cache(s: &str) -> Result<CacheConfig, String> {
    match s {
        "" => Err("expected `database`, `none` or a directory".into()),
        "database" => Ok(CacheConfig::Database),
        "none" => Ok(CacheConfig::None),
        dir => Ok(CacheConfig::Dir(PathBuf::from(dir))),
    }
}

/// `--test-slow-stage`: the stage and the sleep per poll.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SlowStage {
    pub stage: String,
    pub per_poll: Duration,
}

fn parse_slow_stage(s: &str) -> Result<SlowStage, String> {
    let (stage, ms) = s.split_once(':').ok_or("expected STAGE:MS")?;
    let ms: u64 = ms
        .parse()
        .map_err(|_| format!("'{ms}' is not a number of milliseconds"))?;
    Ok(SlowStage {
        stage: stage.to_string(),
        per_poll: Duration::from_millis(ms),
    })
}

fn parse_positive(s: &str) -> Result<f64, String> {
    let v: f64 = s.parse().map_err(|_| format!("'{s}' is not a number"))?;
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(format!("{v} is not a positive number of seconds"))
    }
}

fn parse_lease(s: &str) -> Result<f64, String> {
    let v: f64 = s.parse().map_err(|_| format!("'{s}' is not a number"))?;
    if (0.2..=86_400.0).contains(&v) {
        Ok(v)
    } else {
        Err(format!("{v} s is outside 0.2..=86400"))
    }
}

impl ServeConfig {
    /// The defaults with a database path or URL (for tests and embedding).
    pub fn with_database(database: impl AsRef<std::ffi::OsStr>) -> Self {
        use clap::Parser;
        #[derive(clap::Parser)]
        struct Wrap {
            #[command(flatten)]
            config: ServeConfig,
        }
        let mut config = Wrap::parse_from(["serve"]).config;
        config.database = database.as_ref().to_string_lossy().into_owned();
        config
    }

    /// The largest result stored, bytes: `--max-result-mb` (stored in
    /// chunks, so no database limit on one value applies).
    pub fn max_result_bytes(&self) -> u64 {
        self.max_result_mb.saturating_mul(1 << 20)
    }

    /// What a submission is checked against.
    pub fn limits(&self) -> crate::job::Limits {
        crate::job::Limits {
            max_elements: self.max_elements,
            max_result_bytes: self.max_result_bytes(),
            max_memory_bytes: self.max_job_memory_mb.saturating_mul(1 << 20),
        }
    }

    pub fn cache_max_bytes(&self) -> i64 {
        (self.cache_max_mb * 1024 * 1024) as i64
    }

    pub fn lease_ms(&self) -> i64 {
        (self.lease_seconds * 1e3).round() as i64
    }

    /// How often a running job renews its lease (and reads cancel requests
    /// made on other nodes): a quarter of the lease, at most a second.
    pub fn heartbeat(&self) -> Duration {
        Duration::from_secs_f64((self.lease_seconds / 4.0).min(1.0))
    }

    /// This process's name in the job record: `--node-name`, else host and pid.
    pub fn node(&self) -> String {
        self.node_name.clone().unwrap_or_else(|| {
            let host = std::env::var("HOSTNAME")
                .ok()
                .or_else(|| std::fs::read_to_string("/etc/hostname").ok())
                .map(|h| h.trim().to_string())
                .filter(|h| !h.is_empty())
                .unwrap_or_else(|| "node".into());
            format!("{host}-{}", std::process::id())
        })
    }

    pub fn threads_per_job(&self) -> usize {
        match self.threads {
            Some(t) => t as usize,
            None => {
                let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
                (cores / self.workers as usize).max(1)
            }
        }
    }

    pub fn grace(&self) -> Duration {
        Duration::from_secs_f64(self.grace_period.max(0.0))
    }

    /// Replaces `database` by the contents of `--database-file`, when given.
    pub fn read_database_file(&mut self) -> anyhow::Result<()> {
        if let Some(path) = &self.database_file {
            let text = std::fs::read_to_string(path)
                .map_err(|e| anyhow::anyhow!("--database-file {}: {e}", path.display()))?;
            let url = text.trim();
            anyhow::ensure!(!url.is_empty(), "--database-file {}: the file is empty", path.display());
            self.database = url.to_string();
        }
        Ok(())
    }

    /// Adds `--database-ca-file` to a PostgreSQL `database` URL as its
    /// `sslrootcert` (and `sslmode=verify-full` where the URL sets no
    /// `sslmode`). Refused on SQLite, or where the URL names another
    /// `sslrootcert`; a no-op without the option (and when already applied).
    pub fn apply_database_ca_file(&mut self) -> anyhow::Result<()> {
        let Some(ca) = &self.database_ca_file else {
            return Ok(());
        };
        anyhow::ensure!(
            super::store::Backend::of(&self.database) == super::store::Backend::Postgres,
            "--database-ca-file {}: the database is not a PostgreSQL URL (SQLite has no TLS)",
            ca.display()
        );
        let ca_text = ca.to_string_lossy().into_owned();
        std::fs::metadata(ca).map_err(|e| anyhow::anyhow!("--database-ca-file {}: {e}", ca.display()))?;
        let mut url = url::Url::parse(&self.database).map_err(|e| anyhow::anyhow!("not a PostgreSQL URL: {e}"))?;
        let is = |k: &str, names: &[&str]| names.contains(&k);
        let pairs: Vec<(String, String)> = url.query_pairs().into_owned().collect();
        let root = pairs
            .iter()
            .find(|(k, _)| is(k, &["sslrootcert", "ssl-root-cert", "ssl-ca"]));
        match root {
            Some((_, v)) if *v == ca_text => return Ok(()),
            Some((k, v)) => anyhow::bail!(
                "--database-ca-file {} and the database URL's {k}={v}: give the CA one way",
                ca.display()
            ),
            None => {}
        }
        let has_mode = pairs.iter().any(|(k, _)| is(k, &["sslmode", "ssl-mode"]));
        {
            let mut query = url.query_pairs_mut();
            if !has_mode {
                query.append_pair("sslmode", "verify-full");
            }
            query.append_pair("sslrootcert", &ca_text);
        }
        self.database = url.to_string();
        Ok(())
    }

    /// The configured token, read from the file when given that way.
    pub fn token(&self) -> anyhow::Result<Option<String>> {
        if let Some(token) = &self.api_token {
            return Ok(Some(token.clone()));
        }
        match &self.api_token_file {
            None => Ok(None),
            Some(path) => {
                let text = std::fs::read_to_string(path)
                    .map_err(|e| anyhow::anyhow!("--api-token-file {}: {e}", path.display()))?;
                let token = text.trim();
                anyhow::ensure!(
                    !token.is_empty(),
                    "--api-token-file {}: the file is empty",
                    path.display()
                );
                Ok(Some(token.to_string()))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::ServeConfig;

    #[test]
    fn the_ca_file_becomes_the_urls_root_certificate() {
        let ca = std::env::temp_dir().join(format!("homogenizer-ca-{}.pem", std::process::id()));
        std::fs::write(&ca, "not read here").unwrap();
        let with = |database: &str| {
            let mut c = ServeConfig::with_database(database);
            c.database_ca_file = Some(ca.clone());
            c.apply_database_ca_file().map(|()| c.database)
        };
        let url = with("postgres://u@db.example:5432/jobs").unwrap();
        let parsed = url::Url::parse(&url).unwrap();
        let pairs: Vec<(String, String)> = parsed.query_pairs().into_owned().collect();
        assert_eq!(
            pairs,
            [
                ("sslmode".to_string(), "verify-full".to_string()),
                ("sslrootcert".to_string(), ca.to_string_lossy().into_owned()),
            ]
        );
        // the URL's sslmode is kept; applying twice changes nothing
        let url = with("postgres://u@db.example/jobs?sslmode=verify-ca").unwrap();
        assert!(
            url.contains("sslmode=verify-ca") && !url.contains("verify-full"),
            "{url}"
        );
        let mut c = ServeConfig::with_database(&url);
        c.database_ca_file = Some(ca.clone());
        c.apply_database_ca_file().unwrap();
        assert_eq!(c.database, url);
        // refused: another CA in the URL, SQLite, a missing file
        assert!(with("postgres://u@db/jobs?sslrootcert=/other.pem").is_err());
        assert!(with("jobs.db").is_err());
        let mut c = ServeConfig::with_database("postgres://u@db/jobs");
        c.database_ca_file = Some(ca.with_extension("missing"));
        assert!(c.apply_database_ca_file().is_err());
        std::fs::remove_file(&ca).unwrap();
    }
}
