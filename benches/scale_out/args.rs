//! The arguments after `cargo bench --bench scale_out --` (see main.rs).

pub struct Args {
    pub jobs: usize,
    pub repeats: usize,
    pub workers: Vec<usize>,
    pub cache: String,
    pub claim_jobs: usize,
    pub claim_jobs_result: usize,
    pub claimers: Vec<usize>,
    pub e2e: bool,
    pub claims: bool,
    /// before each run, wait up to this long for the machine to be idle
    pub wait_quiet_s: f64,
    /// a run during which other processes used more cores than this is
    /// discarded and run again (at most `retries` extra runs per configuration)
    pub max_others: f64,
    pub retries: usize,
}

pub fn parse_args() -> Args {
    let mut a = Args {
        jobs: 30,
        repeats: 3,
        workers: vec![1, 2, 3],
        cache: "none".into(),
        claim_jobs: 1000,
        claim_jobs_result: 200,
        claimers: vec![1, 2, 4, 8],
        e2e: true,
        claims: true,
        wait_quiet_s: 0.0,
        max_others: 0.25,
        retries: 3,
    };
    let list = |s: &str| -> Vec<usize> {
        s.split(',')
            .map(|x| {
                x.trim()
                    .parse()
                    .unwrap_or_else(|_| usage(&format!("not a number list: {s}")))
            })
            .collect()
    };
    let mut it = std::env::args().skip(1);
    while let Some(arg) = it.next() {
        let mut value = || it.next().unwrap_or_else(|| usage(&format!("{arg} needs a value")));
        match arg.as_str() {
            "--bench" => {} // cargo bench passes it
            "--jobs" => a.jobs = list(&value())[0],
            "--repeats" => a.repeats = list(&value())[0].max(1),
            "--workers" => a.workers = list(&value()),
            "--cache" => a.cache = value(),
            "--claim-jobs" => a.claim_jobs = list(&value())[0],
            "--claim-jobs-result" => a.claim_jobs_result = list(&value())[0],
            "--claimers" => a.claimers = list(&value()),
            "--max-others" => a.max_others = value().parse().unwrap_or_else(|_| usage("--max-others takes cores")),
            "--retries" => a.retries = list(&value())[0],
            "--wait-quiet" => a.wait_quiet_s = value().parse().unwrap_or_else(|_| usage("--wait-quiet takes seconds")),
            "--only" => match value().as_str() {
                "e2e" => a.claims = false,
                "claims" => a.e2e = false,
                other => usage(&format!("--only {other}: expected e2e or claims")),
            },
            other => usage(&format!("unknown argument {other}")),
        }
    }
    a
}

fn usage(msg: &str) -> ! {
    eprintln!(
        "scale_out: {msg}\nusage: cargo bench --bench scale_out -- [--jobs N] [--repeats N] [--workers 1,2,3] \
         [--cache none|database|DIR] [--claim-jobs N] [--claim-jobs-result N] [--claimers 1,2,4,8] [--only e2e|claims] [--wait-quiet SECONDS] [--max-others CORES] [--retries N]"
    );
    std::process::exit(2)
}
