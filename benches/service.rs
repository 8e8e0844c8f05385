//! Service benchmark (README "Measured"): GET /v1/jobs/{id} latency while two
//! jobs saturate the cores, and submissions per second of small jobs.
//! `cargo bench --bench service` (an in-process server on loopback; the load
//! generator is this bounded loop).

use std::time::{Duration, Instant};

use homogenizer::scenes::Scene;
use homogenizer::service::{self, ServeConfig};
use serde_json::Value;

fn main() {
    let dir = std::env::temp_dir().join(format!("homogenizer-bench-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let mut config = ServeConfig::with_database(dir.join("jobs.db"));
    config.workers = 2;
    config.threads = Some(1);
    config.queue_capacity = 100_000;
    config.grace_period = 0.0;
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    listener.set_nonblocking(true).unwrap();
    let base = format!("http://{}", listener.local_addr().unwrap());
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let server = std::thread::spawn(move || {
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()
            .unwrap();
        runtime.block_on(async move {
            let listener = tokio::net::TcpListener::from_std(listener).unwrap();
            service::serve(listener, config, async move {
                let _ = stopped.await;
            })
            .await
            .unwrap()
        })
    });
    let c = homogenizer::service::client::blocking().build().unwrap();
    while c.get(format!("{base}/readyz")).send().is_err() {
        std::thread::sleep(Duration::from_millis(20));
    }

    // two big jobs keep both workers (one rayon thread each) busy
    let big = serde_json::to_string(&Scene::BarSwing.job_with_fine_cells([12, 12, 50])).unwrap();
    let ids: Vec<String> = (0..2)
        .map(|_| {
            let r: Value = c
                .post(format!("{base}/v1/jobs"))
                .header("content-type", "application/json")
                .body(big.clone())
                .send()
                .unwrap()
                .json()
                .unwrap();
            r["id"].as_str().unwrap().to_string()
        })
        .collect();
    let running = |c: &reqwest::blocking::Client| {
        ids.iter().all(|id| {
            let v: Value = c.get(format!("{base}/v1/jobs/{id}")).send().unwrap().json().unwrap();
            v["status"] == "running"
        })
    };
    while !running(&c) {
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(300)); // past the cheap start of the fem stage
    let mut samples = Vec::new();
    let t = Instant::now();
    while samples.len() < 3000 && t.elapsed() < Duration::from_secs(20) {
        let start = Instant::now();
        let v: Value = c
            .get(format!("{base}/v1/jobs/{}", ids[0]))
            .send()
            .unwrap()
            .json()
            .unwrap();
        let dt = start.elapsed();
        if v["status"] != "running" {
            break;
        }
        samples.push(dt.as_secs_f64() * 1e3);
    }
    let still_running = running(&c);
    samples.sort_by(f64::total_cmp);
    let q = |p: f64| samples[((samples.len() as f64 - 1.0) * p).round() as usize];
    println!(
        "GET /v1/jobs/{{id}} while 2 jobs run ({} samples, both still running at the end: {still_running}): \
         p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
        samples.len(),
        q(0.5),
        q(0.99),
        samples.last().unwrap()
    );
    for id in &ids {
        c.delete(format!("{base}/v1/jobs/{id}")).send().unwrap();
    }

    // submissions per second: small jobs, 1 and 4 concurrent clients
    let mut small = Scene::BarSwing.job_with_fine_cells([2, 2, 6]);
    small.method.modes = 4;
    let small = serde_json::to_string(&small).unwrap();
    for clients in [1usize, 4] {
        let per = 100;
        let t = Instant::now();
        std::thread::scope(|s| {
            for _ in 0..clients {
                let (base, small) = (&base, &small);
                s.spawn(move || {
                    let c = homogenizer::service::client::blocking().build().unwrap();
                    for _ in 0..per {
                        let r = c
                            .post(format!("{base}/v1/jobs"))
                            .header("content-type", "application/json")
                            .body(small.clone())
                            .send()
                            .unwrap();
                        assert_eq!(r.status(), 202);
                    }
                });
            }
        });
        let n = clients * per;
        println!(
            "POST /v1/jobs, small job ({} bytes), {clients} client(s): {n} in {:.2} s = {:.0} submissions/s (workers busy meanwhile)",
            small.len(),
            t.elapsed().as_secs_f64(),
            n as f64 / t.elapsed().as_secs_f64()
        );
    }
    let _ = stop.send(());
    server.join().unwrap();
    let _ = std::fs::remove_dir_all(&dir);
}
