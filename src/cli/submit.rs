//! The service's client: `homogenizer submit JOB.json --server URL [--wait]
//! [--out RESULT.json]`, `homogenizer status ID`, `homogenizer fetch ID`.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use reqwest::StatusCode;
use reqwest::blocking::{Client, RequestBuilder, Response};
use serde_json::Value;

use super::{Failure, StageBar, write_text};

#[derive(clap::Args, Debug)]
pub struct ServerArgs {
    /// Base URL of the job service.
    #[arg(long, env = "HOMOGENIZER_SERVER", default_value = "http://127.0.0.1:8080")]
    pub server: String,
    /// Bearer token of the service.
    #[arg(long, env = "HOMOGENIZER_API_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
}

#[derive(clap::Args, Debug)]
pub struct SubmitArgs {
    pub job: PathBuf,
    #[command(flatten)]
    pub server: ServerArgs,
    /// Wait for the job (progress bar on stderr), then print or write its result.
    #[arg(long)]
    pub wait: bool,
    /// Write the result here (atomically); implies --wait.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Idempotency-Key header: resubmitting with the same key returns the same job. Without
    /// it, submit makes one up (a random UUID) so that it can send the job again when the
    /// submission's answer is lost (a restart) without creating a second job.
    #[arg(long)]
    pub idempotency_key: Option<String>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Seconds to keep retrying while the server cannot be reached or answers 5xx (a restart, a
    /// load balancer between nodes): the submission itself (with its idempotency key) and, with
    /// --wait, following the job and fetching its result; then give up (exit 1). The job itself
    /// is safe in the server's database meanwhile.
    #[arg(long, default_value_t = 300.0)]
    pub retry_for: f64,
}

#[derive(clap::Args, Debug)]
pub struct JobIdArgs {
    /// Job id (as printed by submit).
    pub id: String,
    #[command(flatten)]
    pub server: ServerArgs,
    /// Output file (fetch only; default: stdout), written atomically.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

struct Api {
    client: Client,
    base: String,
    token: Option<String>,
}

impl Api {
    fn new(args: &ServerArgs) -> Result<Self, Failure> {
        let client = crate::service::client::blocking()
            .timeout(Duration::from_secs(600))
            .build()
            .map_err(|e| Failure::Runtime(format!("HTTP client: {e}")))?;
        Ok(Self {
            client,
            base: args.server.trim_end_matches('/').to_string(),
            token: args.token.clone(),
        })
    }

    fn auth(&self, request: RequestBuilder) -> RequestBuilder {
        match &self.token {
            Some(t) => request.bearer_auth(t),
            None => request,
        }
    }

    /// One request; a failure says whether trying again may help.
    fn try_send(&self, request: RequestBuilder) -> Result<Response, Attempt> {
        let response = self.auth(request).send().map_err(|e| Attempt {
            // not reached, cut off, or no answer in time: the server may be restarting
            transient: e.is_connect() || e.is_timeout() || e.is_request() || e.is_body(),
            failure: Failure::Runtime(format!("{}: {e}", self.base)),
        })?;
        let status = response.status();
        if status.is_success() {
            Ok(response)
        } else {
            Err(Attempt {
                transient: status.is_server_error() || status == StatusCode::TOO_MANY_REQUESTS,
                failure: problem(response),
            })
        }
    }

    /// A GET of `path` whose body `read` turns into the answer, tried again
    /// with backoff (0.2 s doubling to 5 s) while failures are transient,
    /// for up to `retry_for` since the first failure.
    fn get_with_retry<T>(
        &self,
        path: &str,
        retry_for: Duration,
        read: impl Fn(Response) -> Result<T, String>,
    ) -> Result<T, Failure> {
        self.with_retry(|| self.client.get(format!("{}{path}", self.base)), retry_for, read)
    }

    /// The request `build` makes, sent again with backoff (0.2 s doubling to
    /// 5 s) while failures are transient, for up to `retry_for` since the
    /// first failure; `read` turns the body into the answer. Only for
    /// requests that are safe to repeat (GETs, a POST with an idempotency key).
    fn with_retry<T>(
        &self,
        build: impl Fn() -> RequestBuilder,
        retry_for: Duration,
        read: impl Fn(Response) -> Result<T, String>,
    ) -> Result<T, Failure> {
        let mut failing_since: Option<Instant> = None;
        let mut backoff = Duration::from_millis(200);
        loop {
            let attempt = self.try_send(build()).and_then(|r| {
                read(r).map_err(|e| Attempt {
                    transient: true,
                    failure: Failure::Runtime(e),
                })
            });
            match attempt {
                Ok(value) => return Ok(value),
                Err(a) if a.transient && failing_since.is_none_or(|t| t.elapsed() < retry_for) => {
                    let since = *failing_since.get_or_insert_with(Instant::now);
                    eprintln!(
                        "{}; trying again in {:.1} s (for up to {:.0} s more)",
                        match &a.failure {
                            Failure::Input(m) | Failure::Runtime(m) => m,
                        },
                        backoff.as_secs_f64(),
                        retry_for.saturating_sub(since.elapsed()).as_secs_f64()
                    );
                    std::thread::sleep(backoff);
                    backoff = (backoff * 2).min(Duration::from_secs(5));
                }
                Err(a) => return Err(a.failure),
            }
        }
    }

    /// Follows the job's event stream until its final `job` event, which it
    /// returns. A stream that breaks (a server restart, a proxy's timeout) is
    /// opened again with backoff (0.2 s doubling to 5 s) for up to
    /// `retry_for` since the last event; each new stream starts with the
    /// job's whole status, so nothing is missed.
    fn follow(&self, id: &str, retry_for: Duration, bar: &StageBar) -> Result<Value, Failure> {
        let mut failing_since: Option<Instant> = None;
        let mut backoff = Duration::from_millis(200);
        loop {
            let request = self
                .client
                .get(format!("{}/v1/jobs/{id}/events", self.base))
                .header("accept", "text/event-stream")
                // a stream lasts as long as the job; the server's keep-alive comments come every 15 s
                .timeout(Duration::from_secs(365 * 24 * 3600));
            let failure = match self.try_send(request) {
                Ok(response) => match read_events(response, bar, &mut || {
                    failing_since = None;
                    backoff = Duration::from_millis(200);
                }) {
                    Ok(job) => return Ok(job),
                    Err(why) => Attempt {
                        transient: true,
                        failure: Failure::Runtime(format!("{}: the event stream broke off ({why})", self.base)),
                    },
                },
                Err(a) => a,
            };
            if !failure.transient || failing_since.is_some_and(|t| t.elapsed() >= retry_for) {
                return Err(failure.failure);
            }
            let since = *failing_since.get_or_insert_with(Instant::now);
            eprintln!(
                "{}; following again in {:.1} s (for up to {:.0} s more)",
                match &failure.failure {
                    Failure::Input(m) | Failure::Runtime(m) => m,
                },
                backoff.as_secs_f64(),
                retry_for.saturating_sub(since.elapsed()).as_secs_f64()
            );
            std::thread::sleep(backoff);
            backoff = (backoff * 2).min(Duration::from_secs(5));
        }
    }

    fn job_with_retry(&self, id: &str, retry_for: Duration) -> Result<Value, Failure> {
        self.get_with_retry(&format!("/v1/jobs/{id}"), retry_for, |r| {
            r.json().map_err(|e| format!("bad status answer: {e}"))
        })
    }

    fn result_with_retry(&self, id: &str, retry_for: Duration) -> Result<String, Failure> {
        self.get_with_retry(&format!("/v1/jobs/{id}/result"), retry_for, |r| {
            r.text().map_err(|e| format!("cannot read the result: {e}"))
        })
    }

    fn job(&self, id: &str) -> Result<Value, Failure> {
        self.job_with_retry(id, Duration::ZERO)
    }

    fn result(&self, id: &str) -> Result<String, Failure> {
        self.result_with_retry(id, Duration::ZERO)
    }
}

/// A failed request, and whether it may succeed if tried again.
struct Attempt {
    transient: bool,
    failure: Failure,
}

/// Reads server-sent events (`event:` and `data:` lines, a blank line ends
/// one) until a `job` event of a finished job, which it returns; progress
/// goes to `bar`; `seen` is called at every event. An error: the stream
/// ended or broke first.
fn read_events(response: Response, bar: &StageBar, seen: &mut dyn FnMut()) -> Result<Value, String> {
    use std::io::BufRead;
    let mut event = String::new();
    let mut data = String::new();
    for line in std::io::BufReader::new(response).lines() {
        let line = line.map_err(|e| e.to_string())?;
        if let Some(e) = line.strip_prefix("event:") {
            event = e.trim().to_string();
        } else if let Some(d) = line.strip_prefix("data:") {
            data.push_str(d.strip_prefix(' ').unwrap_or(d));
        } else if line.is_empty() && !data.is_empty() {
            seen();
            let value: Value = serde_json::from_str(&data).map_err(|e| format!("bad event data: {e}"))?;
            data.clear();
            if let Some(stage) = value["stage"].as_str() {
                bar.update(stage, value["progress"].as_f64().unwrap_or(0.0));
            }
            if event == "job" && matches!(value["status"].as_str(), Some("succeeded" | "failed" | "cancelled")) {
                return Ok(value);
            }
        }
    }
    Err("it ended before the job did".into())
}

/// A problem+json answer as a failure: 4xx is the input's fault (exit 2).
fn problem(response: Response) -> Failure {
    let status = response.status();
    let body: Value = response.json().unwrap_or(Value::Null);
    let mut msg = format!(
        "{} {}: {}",
        status.as_u16(),
        body["title"]
            .as_str()
            .unwrap_or(status.canonical_reason().unwrap_or("")),
        body["detail"].as_str().unwrap_or("")
    );
    if let Some(errors) = body["errors"].as_array().filter(|e| e.len() > 1) {
        for e in errors {
            msg.push_str(&format!(
                "\n  {}: {}",
                e["field"].as_str().unwrap_or(""),
                e["message"].as_str().unwrap_or("")
            ));
        }
    }
    if status.is_client_error() && status != StatusCode::TOO_MANY_REQUESTS {
        Failure::Input(msg)
    } else {
        Failure::Runtime(msg)
    }
}

pub fn submit(args: &SubmitArgs) -> Result<(), Failure> {
    let text =
        std::fs::read_to_string(&args.job).map_err(|e| Failure::Input(format!("{}: {e}", args.job.display())))?;
    let api = Api::new(&args.server)?;
    // The server may store the job and then go away before its answer
    // arrives (a restart: the job may even be running already). Sent again
    // with the same key, the submission returns that job (200) instead of
    // creating a second one, so it is retried like the GETs.
    let key = args
        .idempotency_key
        .clone()
        .unwrap_or_else(|| uuid::Uuid::new_v4().to_string());
    let retry_for = Duration::from_secs_f64(args.retry_for.max(0.0));
    let accepted: Value = api.with_retry(
        || {
            api.client
                .post(format!("{}/v1/jobs", api.base))
                .header("content-type", "application/json")
                .header("idempotency-key", &key)
                .body(text.clone())
        },
        retry_for,
        |r| r.json().map_err(|e| format!("bad submit answer: {e}")),
    )?;
    let id = accepted["id"].as_str().unwrap_or_default().to_string();
    if !(args.wait || args.out.is_some()) {
        println!("{accepted}");
        return Ok(());
    }
    if !args.quiet {
        eprintln!("job {id} accepted");
    }
    let bar = StageBar::new(args.quiet);
    let status = api.follow(&id, retry_for, &bar)?;
    bar.finish();
    match status["status"].as_str() {
        Some("succeeded") => write_text(&api.result_with_retry(&id, retry_for)?, args.out.as_deref()),
        other => Err(Failure::Runtime(format!(
            "job {id} {}: {}: {}",
            other.unwrap_or("?"),
            status["error"]["code"].as_str().unwrap_or(""),
            status["error"]["message"].as_str().unwrap_or("")
        ))),
    }
}

pub fn status(args: &JobIdArgs) -> Result<(), Failure> {
    let job = Api::new(&args.server)?.job(&args.id)?;
    write_text(&job.to_string(), args.out.as_deref())
}

pub fn fetch(args: &JobIdArgs) -> Result<(), Failure> {
    let result = Api::new(&args.server)?.result(&args.id)?;
    write_text(&result, args.out.as_deref())
}
