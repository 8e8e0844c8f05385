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
    /// SQLite database file; created if missing, WAL mode, migrations applied at start.
    #[arg(long, env = "HOMOGENIZER_DATABASE", default_value = "homogenizer.db")]
    pub database: PathBuf,
    /// Jobs run concurrently.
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
    /// Queued jobs at most (more: 429 with Retry-After).
    #[arg(long, env = "HOMOGENIZER_QUEUE_CAPACITY", default_value_t = 100)]
    pub queue_capacity: u32,
    /// Fine-model cache directory shared by all workers (default: no cache).
    #[arg(long, env = "HOMOGENIZER_CACHE")]
    pub cache: Option<PathBuf>,
    /// Runs of a job interrupted by a crash before it fails for good.
    #[arg(long, env = "HOMOGENIZER_MAX_ATTEMPTS", default_value_t = 3)]
    pub max_attempts: u32,
    /// Seconds running jobs get to finish at SIGTERM before they are stopped and re-queued.
    #[arg(long, env = "HOMOGENIZER_GRACE_PERIOD", default_value_t = 30.0)]
    pub grace_period: f64,
    /// Least milliseconds between two progress writes of a job to the database.
    #[arg(long, env = "HOMOGENIZER_PROGRESS_INTERVAL_MS", default_value_t = 250)]
    pub progress_interval_ms: u64,
    /// Log lines as JSON (structured) instead of text.
    #[arg(long, env = "HOMOGENIZER_LOG_JSON")]
    pub log_json: bool,
}

impl ServeConfig {
    /// The defaults with a database path (for tests and embedding).
    pub fn with_database(database: impl Into<PathBuf>) -> Self {
        use clap::Parser;
        #[derive(clap::Parser)]
        struct Wrap {
            #[command(flatten)]
            config: ServeConfig,
        }
        let mut config = Wrap::parse_from(["serve"]).config;
        config.database = database.into();
        config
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
