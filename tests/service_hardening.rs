//! Issue 14's defects of the job service, each as it was found, on both
//! backends: strict parsing, bounded metrics, problem+json everywhere, the
//! auth scheme's case, resource bounds at submission, a result that cannot
//! be stored, connection hygiene, the wall-time limit, the client's
//! retries; and issue 15's one intake (the file-import job forms over HTTP).

mod service_common;

use std::io::{Read, Write};
use std::net::TcpStream;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use homogenizer::formats::msh::{self, MshVersion};
use homogenizer::formats::{tetgen, veg};
use serde_json::{Value, json};
use service_common::*;

const TOKEN: &str = "tok";

fn authed(c: &reqwest::blocking::Client, method: reqwest::Method, url: &str) -> reqwest::blocking::RequestBuilder {
    c.request(method, url).bearer_auth(TOKEN)
}

fn post_text(c: &reqwest::blocking::Client, url: &str, body: String) -> reqwest::blocking::Response {
    authed(c, reqwest::Method::POST, url)
        .header("content-type", "application/json")
        .body(body)
        .send()
        .unwrap()
}

fn job_count(c: &reqwest::blocking::Client, server: &Server) -> usize {
    let list: Value = authed(c, reqwest::Method::GET, &server.url("/v1/jobs?limit=100"))
        .send()
        .unwrap()
        .json()
        .unwrap();
    list["jobs"].as_array().unwrap().len()
}

/// Items 5, 9 and 4 (at submission): each refused with a problem naming the
/// field and the range, nothing stored; item 6: made-up methods do not grow
/// /metrics; item 9: `bearer` in any case, `%ff` ids.
fn refused_inputs_name_the_problem_and_store_nothing(backend: Backend) {
    let server = Server::start(backend, |c| {
        c.api_token = Some(TOKEN.into());
        c.max_elements = 5000;
        c.max_result_mb = 1;
    });
    let c = client();
    let jobs = server.url("/v1/jobs");
    let job = small_job();
    let text = job.to_string();

    // item 5: one job object, objects where the format has structs
    let cases: Vec<(String, u16, &str)> = vec![
        (format!("{text} xyz"), 400, "trailing characters"),
        (format!("{text}{text}"), 400, "trailing characters"),
        (format!("{text}\n{{}}"), 400, "trailing characters"),
        (
            {
                let o = job.as_object().unwrap();
                serde_json::to_string(&vec![
                    o["fine_mesh"].clone(),
                    Value::Null,
                    o["coarse_grid"].clone(),
                    o["fixed"].clone(),
                    o["method"].clone(),
                ])
                .unwrap()
            },
            400,
            "invalid type: sequence",
        ),
        (
            {
                let mut j = job.clone();
                let m = j["fine_mesh"]["materials"][0].clone();
                j["fine_mesh"]["materials"][0] = json!([m["youngs_modulus"], m["poisson_ratio"], m["density"]]);
                j.to_string()
            },
            400,
            "fine_mesh.materials[0]",
        ),
        (
            {
                let mut j = job.clone();
                j["coarse_grid"] = json!([[2, 2, 4]]);
                j.to_string()
            },
            400,
            "coarse_grid",
        ),
    ];
    for (body, status, needle) in cases {
        let problem = assert_problem(post_text(&c, &jobs, body.clone()), status, needle);
        assert_eq!(problem["type"], "/problems/malformed-job", "{body:.200}");
    }

    // item 4: bounds at submission, each naming the field and the range
    let edited = |edit: &dyn Fn(&mut Value)| {
        let mut j = job.clone();
        edit(&mut j);
        j.to_string()
    };
    let nv = job["fine_mesh"]["vertices"].as_array().unwrap().len();
    let cases: Vec<(String, &str)> = vec![
        (edited(&|j| j["method"]["modes"] = json!(1e9)), "method.modes"),
        (
            edited(&|j| j["method"]["max_frequency_hz"] = json!(-5.0)),
            "method.max_frequency_hz: must be finite and > 0",
        ),
        (
            edited(&|j| j["method"]["max_frequency_hz"] = json!(0.0)),
            "method.max_frequency_hz: must be finite and > 0",
        ),
        (
            edited(&|j| j["method"]["target"] = json!({"freq_err": -0.03})),
            "method.target.freq_err: must lie in (0, 1]",
        ),
        (
            edited(&|j| {
                j["method"]["training_set"] = json!("scene");
                j.as_object_mut().unwrap().remove("validation");
            }),
            "method.training_set: scene needs the job's load case",
        ),
        (
            edited(&|j| j["method"]["modes"] = json!(3 * nv)),
            "free degrees of freedom",
        ),
        (
            edited(&|j| j["fine_mesh"]["materials"][0]["youngs_modulus"] = json!(5e-324)),
            "fine_mesh.materials[0].youngs_modulus: must lie in [1e-3, 1e15] Pa",
        ),
        (
            edited(&|j| j["fine_mesh"]["materials"][0]["youngs_modulus"] = json!(1e300)),
            "fine_mesh.materials[0].youngs_modulus",
        ),
        (
            edited(&|j| j["fine_mesh"]["materials"][0]["density"] = json!(1e-300)),
            "fine_mesh.materials[0].density",
        ),
        // the coarse grid counts against --max-elements
        (
            edited(&|j| j["coarse_grid"]["cells"] = json!([10, 10, 10])),
            "coarse_grid.cells: the job has",
        ),
        // the result would exceed --max-result-mb
        (
            edited(&|j| j["coarse_grid"]["cells"] = json!([5, 5, 30])),
            "coarse_grid.cells: the result would take at least",
        ),
        // item 1: N copies of one tet
        (
            edited(&|j| {
                let t = j["fine_mesh"]["tets"][0].clone();
                let tets = j["fine_mesh"]["tets"].as_array_mut().unwrap();
                tets.extend(std::iter::repeat_n(t, 50));
                j["fine_mesh"].as_object_mut().unwrap().remove("element_materials");
            }),
            "duplicate tet",
        ),
        // ... or one tet on copies of its vertices
        (
            edited(&|j| {
                let t = j["fine_mesh"]["tets"][0].as_array().unwrap().clone();
                let verts = j["fine_mesh"]["vertices"].as_array_mut().unwrap();
                let base = verts.len();
                for v in &t {
                    let p = verts[v.as_u64().unwrap() as usize].clone();
                    verts.push(p);
                }
                j["fine_mesh"]["tets"]
                    .as_array_mut()
                    .unwrap()
                    .push(json!([base, base + 1, base + 2, base + 3]));
                j["fine_mesh"].as_object_mut().unwrap().remove("element_materials");
            }),
            "at the same positions",
        ),
    ];
    for (body, needle) in cases {
        let problem = assert_problem(post_text(&c, &jobs, body), 422, needle);
        assert_eq!(problem["type"], "/problems/invalid-job");
    }
    assert_eq!(job_count(&c, &server), 0, "nothing refused is stored");

    // item 7: an integer-valued float is an integer
    let r = post_text(&c, &jobs, edited(&|j| j["method"]["modes"] = json!(4.0)));
    assert_eq!(r.status(), 202, "{}", r.text().unwrap());
    let id = r.json::<Value>().unwrap()["id"].as_str().unwrap().to_string();
    // (finished before /metrics is measured below: its stages add histogram lines)
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let status: Value = authed(&c, reqwest::Method::GET, &server.url(&format!("/v1/jobs/{id}")))
            .send()
            .unwrap()
            .json()
            .unwrap();
        if terminal(&status) {
            assert_eq!(status["status"], "succeeded", "{status}");
            break;
        }
        assert!(Instant::now() < deadline, "{status}");
        std::thread::sleep(Duration::from_millis(20));
    }

    // item 9: a job id that is not UTF-8, and the scheme's case
    assert_problem(
        authed(&c, reqwest::Method::GET, &server.url("/v1/jobs/%ff"))
            .send()
            .unwrap(),
        400,
        "job id",
    );
    assert_problem(
        authed(&c, reqwest::Method::DELETE, &server.url("/v1/jobs/%ff%fe/result"))
            .send()
            .unwrap(),
        405,
        "DELETE",
    );
    for scheme in ["bearer", "BEARER", "Bearer", "bEaReR"] {
        let r = c
            .get(server.url("/v1/jobs"))
            .header("authorization", format!("{scheme} {TOKEN}"))
            .send()
            .unwrap();
        assert_eq!(r.status(), 200, "{scheme}");
    }
    assert_problem(
        c.get(server.url("/v1/jobs"))
            .header("authorization", format!("Basic {TOKEN}"))
            .send()
            .unwrap(),
        401,
        "Bearer",
    );

    // item 6: made-up methods map to one label, token or not
    let before = c.get(server.url("/metrics")).send().unwrap().text().unwrap().len();
    for i in 0..300 {
        let m = reqwest::Method::from_bytes(format!("M{i}X").as_bytes()).unwrap();
        let _ = c.request(m, server.url("/v1/jobs")).send().unwrap();
    }
    let metrics = c.get(server.url("/metrics")).send().unwrap().text().unwrap();
    assert!(!metrics.contains("M17X"), "{metrics}");
    assert!(
        metrics.contains("route=\"OTHER "),
        "made-up methods have one label:\n{metrics}"
    );
    assert!(
        metrics.len() < before + 2000,
        "/metrics grew from {before} to {} bytes",
        metrics.len()
    );
    server.stop().unwrap();
}

fn vega(rel: &str) -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/vega").join(rel)).unwrap()
}

/// Issue 15, item 1: every file-import job form of openapi.yaml runs over
/// HTTP (it was refused with a 422 naming Rust functions).
fn file_import_jobs_run_over_http(backend: Backend) {
    let server = Server::start(backend, |c| {
        c.workers = 1;
        c.threads = Some(2);
        c.max_elements = 5000;
    });
    let c = client();
    let beam = vega("beam3/beam3_tet.veg");
    let imported = veg::read("beam3_tet.veg", &beam, &|n: &str| Err(format!("no include {n}"))).unwrap();
    let material = serde_json::to_value(imported.materials[0]).unwrap();
    let (node, ele) = tetgen::write(&imported);
    let method = json!({"modes": 4});
    let forms = [
        (
            "veg",
            json!({"fine_mesh": {"format": "veg", "data": beam}, "coarse_grid": {"cells": [1, 1, 3]}, "method": method}),
        ),
        (
            "veg with includes",
            json!({"fine_mesh": {"format": "veg", "data": vega("turtle/turtle-volumetric-heterogeneous.veg"),
                    "files": {"shellElementList.txt": vega("turtle/shellElementList.txt"),
                              "nonShellElementList.txt": vega("turtle/nonShellElementList.txt")}},
                   "coarse_grid": {"cells": [2, 2, 2]}, "method": {"name": "average"}}),
        ),
        (
            "msh",
            json!({"fine_mesh": {"format": "msh", "data": msh::write(&imported, MshVersion::V41), "materials": [material]},
                   "coarse_grid": {"cells": [1, 1, 3]}, "method": method}),
        ),
        (
            "tetgen",
            json!({"fine_mesh": {"format": "tetgen", "data": node, "files": {"ele": ele}, "materials": [material]},
                   "coarse_grid": {"cells": [1, 1, 3]}, "method": method}),
        ),
    ];
    let mut ids = Vec::new();
    for (name, job) in &forms {
        assert_schema("Job", job);
        let r = post_job(&c, &server.url("/v1/jobs"), job);
        assert_eq!(r.status(), 202, "{name}: {}", r.text().unwrap());
        ids.push((name, r.json::<Value>().unwrap()["id"].as_str().unwrap().to_string()));
    }
    let mut beams = Vec::new();
    for (name, id) in ids {
        let done = wait_for(
            &c,
            &server.url(&format!("/v1/jobs/{id}")),
            Duration::from_secs(120),
            terminal,
        );
        assert_eq!(done["status"], "succeeded", "{name}: {done}");
        let result = get_json(&c, &server.url(&format!("/v1/jobs/{id}/result")));
        assert_schema("Result", &result);
        if *name != "veg with includes" {
            beams.push((name, result["elements"].clone()));
        }
    }
    // one mesh in three formats, one material: the same coarse elements
    for (name, elements) in &beams[1..] {
        assert_eq!(elements.as_array().unwrap().len(), 18, "{name}");
        for (a, b) in elements.as_array().unwrap().iter().zip(beams[0].1.as_array().unwrap()) {
            assert_eq!(a["density"], b["density"], "{name}");
        }
    }
    // a file the import cannot read: 422 naming the file and line
    let bad = json!({"fine_mesh": {"format": "veg", "data": "*VERTICES\n2 3 0 0\n1 0 0\n"}, "coarse_grid": {"cells": [1, 1, 1]}});
    assert_problem(post_job(&c, &server.url("/v1/jobs"), &bad), 422, "fine_mesh.data");
    server.stop().unwrap();
}

/// Item 4's last part: a run that succeeded but whose result the database
/// refuses fails once with that reason (it ran three times, then said
/// "its lease expired").
fn a_result_that_cannot_be_stored_fails_the_job_once_with_the_reason(backend: Backend) {
    let server = Server::start(backend, |c| {
        c.lease_seconds = 0.5;
        c.threads = Some(2);
    });
    let refuse: &[&'static str] = match backend {
        Backend::Sqlite => &[
            "CREATE TRIGGER refuse_results BEFORE INSERT ON results BEGIN SELECT RAISE(ABORT, 'disk full (test)'); END",
        ],
        Backend::Postgres => &[
            "CREATE FUNCTION refuse_results() RETURNS trigger LANGUAGE plpgsql AS $$ BEGIN RAISE EXCEPTION 'disk full (test)'; END $$",
            "CREATE TRIGGER refuse_results BEFORE INSERT ON results FOR EACH ROW EXECUTE FUNCTION refuse_results()",
        ],
    };
    execute_sql(&server.database, refuse);
    let c = client();
    let r = post_job(&c, &server.url("/v1/jobs"), &small_job());
    assert_eq!(r.status(), 202);
    let id = r.json::<Value>().unwrap()["id"].as_str().unwrap().to_string();
    let url = server.url(&format!("/v1/jobs/{id}"));
    let done = wait_for(&c, &url, Duration::from_secs(60), terminal);
    assert_eq!(done["status"], "failed", "{done}");
    assert_eq!(done["error"]["code"], "result_not_stored", "{done}");
    let message = done["error"]["message"].as_str().unwrap();
    assert!(message.contains("disk full (test)"), "{message}");
    assert_eq!(done["attempts"], 1);
    // several lease periods later: still failed once, never run again
    std::thread::sleep(Duration::from_millis(1500));
    let later = get_json(&c, &url);
    assert_eq!(
        (&later["status"], &later["attempts"]),
        (&json!("failed"), &json!(1)),
        "{later}"
    );
    server.stop().unwrap();
}

/// Reads until the server closes the connection; false if it is still
/// open after `within`.
fn closed_by_server(s: &mut TcpStream, within: Duration) -> bool {
    s.set_read_timeout(Some(within)).unwrap();
    let mut buf = [0u8; 1024];
    loop {
        match s.read(&mut buf) {
            Ok(0) => return true,
            Ok(_) => continue,
            Err(e) if e.kind() == std::io::ErrorKind::ConnectionReset => return true,
            Err(_) => return false,
        }
    }
}

/// Item 2: idle connections and ones stalled in their request line or
/// body are closed by the server, the connections are bounded, and
/// /healthz answers throughout.
fn idle_and_slow_connections_are_closed_and_health_still_answers(backend: Backend) {
    let server = Server::start(backend, |c| {
        c.header_timeout = 1.0;
        c.body_timeout = 1.0;
        c.max_connections = 400;
    });
    let addr = server.base.strip_prefix("http://").unwrap().to_string();
    let c = client();
    let mut sockets: Vec<TcpStream> = (0..300)
        .map(|i| {
            let mut s = TcpStream::connect(&addr).unwrap();
            match i % 3 {
                0 => {}                                                                     // says nothing
                1 => s.write_all(b"GET /healthz HT").unwrap(),                              // a partial request line
                _ => s.write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\nX-Slow: ").unwrap(), // partial headers
            }
            s
        })
        .collect();
    for _ in 0..10 {
        assert_eq!(c.get(server.url("/healthz")).send().unwrap().status(), 200);
    }
    for (i, s) in sockets.iter_mut().enumerate() {
        assert!(closed_by_server(s, Duration::from_secs(10)), "socket {i} is still open");
    }
    // a kept-alive connection idle after its request: closed by the same timeout
    let mut kept = TcpStream::connect(&addr).unwrap();
    kept.write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n").unwrap();
    assert!(
        closed_by_server(&mut kept, Duration::from_secs(10)),
        "an idle kept-alive connection is still open"
    );
    // a body that stalls: 408 within the body timeout
    let mut s = TcpStream::connect(&addr).unwrap();
    s.write_all(b"POST /v1/jobs HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: 1000\r\n\r\n{\"fine_mesh\": ")
        .unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let mut answer = String::new();
    let _ = s.read_to_string(&mut answer);
    assert!(answer.starts_with("HTTP/1.1 408"), "{answer}");
    assert!(answer.contains("application/problem+json"), "{answer}");
    server.stop().unwrap();

    // at the connection bound, a new connection waits until an idle one is closed
    let server = Server::start(backend, |c| {
        c.header_timeout = 0.5;
        c.max_connections = 8;
    });
    let addr = server.base.strip_prefix("http://").unwrap().to_string();
    // wait_ready's connection may still be open: let it time out first
    std::thread::sleep(Duration::from_millis(600));
    let idle: Vec<TcpStream> = (0..8).map(|_| TcpStream::connect(&addr).unwrap()).collect();
    let r = client().get(server.url("/healthz")).send().unwrap();
    assert_eq!(r.status(), 200);
    drop(idle);
    server.stop().unwrap();
}

/// Item 4: the cost model at submission. A job whose estimated peak memory
/// is over --max-job-memory-mb is refused (422) with the estimate, what it
/// comes from and the limit; one under it runs.
fn a_job_over_the_memory_bound_is_refused_with_the_estimate(backend: Backend) {
    let small: homogenizer::job::Job = serde_json::from_value(small_job()).unwrap();
    let small_mib = homogenizer::job::estimate_cost(&small).memory_bytes.div_ceil(1 << 20);
    let server = Server::start(backend, |c| c.max_job_memory_mb = small_mib);
    let c = client();
    let mut bigger = small_job();
    bigger["method"]["modes"] = json!(12);
    let bigger_job: homogenizer::job::Job = serde_json::from_value(bigger.clone()).unwrap();
    let bigger_mib = homogenizer::job::estimate_cost(&bigger_job)
        .memory_bytes
        .div_ceil(1 << 20);
    assert!(bigger_mib > small_mib, "{bigger_mib} vs {small_mib}");
    let problem = assert_problem(
        post_job(&c, &server.url("/v1/jobs"), &bigger),
        422,
        &format!("the run would need about {bigger_mib} MiB of memory"),
    );
    let detail = problem.to_string();
    for needle in [
        "fine DOFs",
        "Cholesky factor entries",
        "12 modes, 78 derivative pairs",
        &format!("at most {small_mib} MiB (--max-job-memory-mb)"),
    ] {
        assert!(detail.contains(needle), "{needle:?} not in {detail}");
    }
    let r = post_job(&c, &server.url("/v1/jobs"), &small_job());
    assert_eq!(r.status(), 202, "{}", r.text().unwrap());
    server.stop().unwrap();
}

/// Item 3's wall-time limit: a run longer than --max-job-seconds fails with
/// that reason.
fn a_run_over_max_job_seconds_fails_with_that_reason(backend: Backend) {
    let server = Server::start(backend, |c| {
        c.max_job_seconds = Some(0.2);
        c.threads = Some(2);
    });
    let c = client();
    let r = post_job(&c, &server.url("/v1/jobs"), &slow_job());
    assert_eq!(r.status(), 202);
    let id = r.json::<Value>().unwrap()["id"].as_str().unwrap().to_string();
    let done = wait_for(
        &c,
        &server.url(&format!("/v1/jobs/{id}")),
        Duration::from_secs(60),
        terminal,
    );
    assert_eq!(done["status"], "failed", "{done}");
    assert_eq!(done["error"]["code"], "time_limit", "{done}");
    assert!(
        done["error"]["message"].as_str().unwrap().contains("--max-job-seconds"),
        "{done}"
    );
    server.stop().unwrap();
}

/// Item 3: a cancel is seen inside the modes stage (at every Lanczos step),
/// not only after it: this job's modes stage takes about 10 s on the 2-core
/// dev VM (150 modes of the 13k-tet bar), the cancel under a second.
fn a_cancel_is_seen_inside_the_modes_stage(backend: Backend) {
    let server = Server::start(backend, |c| c.threads = Some(2));
    let c = client();
    let mut job = homogenizer::scenes::Scene::BarSwing.job();
    job.method.modes = 150;
    job.method.name = homogenizer::job::MethodName::LinearModal;
    let r = post_job(&c, &server.url("/v1/jobs"), &serde_json::to_value(job).unwrap());
    assert_eq!(r.status(), 202);
    let id = r.json::<Value>().unwrap()["id"].as_str().unwrap().to_string();
    let url = server.url(&format!("/v1/jobs/{id}"));
    wait_for(&c, &url, Duration::from_secs(60), |j| j["stage"] == "modes");
    // past the factorisation, into the Lanczos iterations
    std::thread::sleep(Duration::from_millis(300));
    let asked = Instant::now();
    let r = c.delete(&url).send().unwrap();
    assert_eq!(r.status(), 202, "{}", r.text().unwrap());
    let done = wait_for(&c, &url, Duration::from_secs(60), terminal);
    let took = asked.elapsed();
    assert_eq!(done["status"], "cancelled", "{done}");
    assert!(done["error"]["message"].as_str().unwrap().contains("modes"), "{done}");
    // the uncancelled stage has ~9 s to go here; a cancel between stages took that long
    assert!(took < Duration::from_secs(5), "the cancel took {took:?}");
    server.stop().unwrap();
}

/// Item 8: `submit --wait` outlives a server restart during the job.
fn submit_wait_survives_a_server_restart(backend: Backend) {
    let dir = TempDir::new("restart");
    let database = fresh_database(backend, dir.path());
    let server = Process::start(&database, &["--lease-seconds", "1", "--threads", "2"]);
    let addr = server.base.strip_prefix("http://").unwrap().to_string();
    let job = dir.path().join("job.json");
    let out = dir.path().join("result.json");
    std::fs::write(&job, slow_job().to_string()).unwrap();
    let mut submit = Command::new(env!("CARGO_BIN_EXE_homogenizer"))
        .args([
            "submit",
            job.to_str().unwrap(),
            "--server",
            &server.base,
            "--wait",
            "--quiet",
        ])
        .arg("--out")
        .arg(&out)
        .spawn()
        .unwrap();
    let c = client();
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let list = get_json(&c, &server.url("/v1/jobs?status=running"));
        if !list["jobs"].as_array().unwrap().is_empty() {
            break;
        }
        assert!(Instant::now() < deadline, "the job never ran");
        std::thread::sleep(Duration::from_millis(20));
    }
    server.kill9();
    std::thread::sleep(Duration::from_millis(700));
    let _again = Process::start_at(&addr, &database, &["--lease-seconds", "1", "--threads", "2"]);
    let status = submit.wait().unwrap();
    assert!(status.success(), "submit --wait failed across a restart");
    let result: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_schema("Result", &result);
}

/// Item 8, the submission's own race (what made
/// `submit_wait_survives_a_server_restart` fail about once in 8 runs on
/// PostgreSQL): the server stores the job, wakes a worker and is killed
/// before its 202 reaches the client, so the job runs while `submit` sees
/// only a connection error. `submit` now sends the job again, with the same
/// idempotency key (made up when none is given), and gets the job the
/// server stored. A fake server here drops the first request unanswered.
#[test]
fn submit_sends_a_lost_submission_again_with_the_same_idempotency_key() {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let base = format!("http://{}", listener.local_addr().unwrap());
    let fake = std::thread::spawn(move || {
        let mut keys = Vec::new();
        for answer in [false, true] {
            let (mut s, _) = listener.accept().unwrap();
            s.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
            // the whole request: its head, then Content-Length bytes of body
            let mut got = Vec::new();
            let mut buf = [0u8; 4096];
            let head_end = loop {
                let n = s.read(&mut buf).unwrap();
                assert!(n > 0, "the request ended early");
                got.extend_from_slice(&buf[..n]);
                if let Some(i) = got.windows(4).position(|w| w == b"\r\n\r\n") {
                    break i + 4;
                }
            };
            let head = String::from_utf8_lossy(&got[..head_end]).to_ascii_lowercase();
            let header = |name: &str| {
                head.lines()
                    .find_map(|l| l.strip_prefix(&format!("{name}:")).map(|v| v.trim().to_string()))
            };
            let length: usize = header("content-length").unwrap().parse().unwrap();
            while got.len() < head_end + length {
                let n = s.read(&mut buf).unwrap();
                assert!(n > 0, "the body ended early");
                got.extend_from_slice(&buf[..n]);
            }
            keys.push(header("idempotency-key"));
            if answer {
                let body = r#"{"id":"00000000-0000-4000-8000-000000000001","status":"queued"}"#;
                write!(
                    s,
                    "HTTP/1.1 202 Accepted\r\ncontent-type: application/json\r\ncontent-length: {}\r\nconnection: close\r\n\r\n{body}",
                    body.len()
                )
                .unwrap();
            }
            // else: dropped unanswered, as by a server killed after its commit
        }
        keys
    });
    let dir = TempDir::new("lost-submission");
    let job = dir.path().join("job.json");
    std::fs::write(&job, small_job().to_string()).unwrap();
    let run = Command::new(env!("CARGO_BIN_EXE_homogenizer"))
        .args(["submit", job.to_str().unwrap(), "--server", &base, "--retry-for", "20"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{stderr}");
    assert!(stderr.contains("trying again"), "{stderr}");
    let printed: Value = serde_json::from_slice(&run.stdout).unwrap();
    assert_eq!(printed["id"], "00000000-0000-4000-8000-000000000001");
    let keys = fake.join().unwrap();
    assert!(keys[0].as_deref().is_some_and(|k| !k.is_empty()), "{keys:?}");
    assert_eq!(keys[0], keys[1], "the second submission must repeat the first's key");
}

/// Item 9 / "results are streamed": a result is stored in chunks of
/// `RESULT_CHUNK_BYTES` and the download streams them, byte for byte, with
/// its Content-Length (multibyte characters across the cuts); a result
/// stored whole before migration 0003 still downloads.
fn a_large_result_is_stored_in_chunks_and_streamed_byte_for_byte(backend: Backend) {
    use homogenizer::service::config::Role;
    use homogenizer::service::store::{RESULT_CHUNK_BYTES, Store};
    // no workers: the test's store claims the jobs
    let server = Server::start(backend, |c| c.role = Role::Api);
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let store = runtime.block_on(Store::open(&server.database)).unwrap();
    let job = small_job().to_string();
    const CHUNKED: &str = "00000000-0000-4000-8000-000000000001";
    const WHOLE: &str = "00000000-0000-4000-8000-000000000002";
    let pad = "a\u{3bd}\u{20ac}\u{1f600}".repeat(RESULT_CHUNK_BYTES * 5 / 2 / 10);
    let result = format!("{{\"pad\":\"{pad}\"}}");
    runtime.block_on(async {
        for id in [CHUNKED, WHOLE] {
            store.insert(id, &job, None, &[], 100).await.unwrap();
        }
        let claimed = store.claim("test", 60_000).await.unwrap().unwrap();
        assert_eq!(claimed.row.id, CHUNKED);
        assert!(store.succeed(CHUNKED, &claimed.lease, &result, "{}").await.unwrap());
        let stored = store.result_info(CHUNKED).await.unwrap().unwrap();
        assert_eq!(stored.bytes, Some(result.len() as u64));
        assert_eq!(stored.chunks as usize, result.len().div_ceil(RESULT_CHUNK_BYTES));
        assert!(stored.chunks >= 3, "{stored:?}");
    });
    execute_sql(
        &server.database,
        &[
            "UPDATE jobs SET status = 'succeeded' WHERE id = '00000000-0000-4000-8000-000000000002'",
            "INSERT INTO results (job_id, result) VALUES ('00000000-0000-4000-8000-000000000002', '{\"whole\":true}')",
        ],
    );
    let c = client();
    let r = c.get(server.url(&format!("/v1/jobs/{CHUNKED}/result"))).send().unwrap();
    assert_eq!(r.status(), 200);
    assert_eq!(r.content_length(), Some(result.len() as u64));
    assert_eq!(r.headers()["content-type"], "application/json");
    let body = r.bytes().unwrap();
    assert!(body == result.as_bytes(), "the download differs from the stored result");
    let r = c.get(server.url(&format!("/v1/jobs/{WHOLE}/result"))).send().unwrap();
    assert_eq!(r.status(), 200);
    assert_eq!(r.text().unwrap(), "{\"whole\":true}");
    runtime.block_on(store.close());
    server.stop().unwrap();
}

/// Item 9 / "problem+json on every 4xx": each kind of refusal the server
/// itself makes (unknown route, method, path and query extractors, header
/// values, too many or too large header fields, a long target) is
/// application/problem+json naming the problem. Only a head beyond hyper's
/// own bounds (512 fields, 256 KiB) gets hyper's bare status, before any
/// handler runs.
#[test]
fn every_refusal_of_a_request_is_problem_json() {
    let server = Server::start(Backend::Sqlite, |c| c.api_token = Some(TOKEN.into()));
    let c = client();
    let get = |path: &str| authed(&c, reqwest::Method::GET, &server.url(path));
    assert_problem(get("/v1/nothing").send().unwrap(), 404, "no route GET /v1/nothing");
    assert_problem(get("/").send().unwrap(), 404, "no route");
    assert_problem(
        authed(&c, reqwest::Method::POST, &server.url("/healthz"))
            .send()
            .unwrap(),
        405,
        "POST is not allowed",
    );
    assert_problem(
        authed(&c, reqwest::Method::PUT, &server.url("/v1/jobs"))
            .send()
            .unwrap(),
        405,
        "PUT",
    );
    assert_problem(get("/v1/jobs/not-a-uuid").send().unwrap(), 400, "not a UUID");
    assert_problem(get("/v1/jobs/%ff/events").send().unwrap(), 400, "job id");
    assert_problem(
        get("/v1/jobs/00000000-0000-4000-8000-000000000009/result")
            .send()
            .unwrap(),
        404,
        "no job with id",
    );
    assert_problem(get("/v1/jobs?limit=%ff").send().unwrap(), 400, "limit");
    assert_problem(get("/v1/jobs?status=").send().unwrap(), 400, "unknown status ''");
    // header values: not UTF-8, too long, wrong media type
    let bad = reqwest::header::HeaderValue::from_bytes(b"Bearer \xff\xfe").unwrap();
    assert_problem(
        c.get(server.url("/v1/jobs"))
            .header("authorization", bad)
            .send()
            .unwrap(),
        401,
        "Bearer",
    );
    assert_problem(
        authed(&c, reqwest::Method::POST, &server.url("/v1/jobs"))
            .header("content-type", "application/json")
            .header("idempotency-key", "k".repeat(300))
            .body("{}")
            .send()
            .unwrap(),
        400,
        "Idempotency-Key",
    );
    assert_problem(
        authed(&c, reqwest::Method::POST, &server.url("/v1/jobs"))
            .header("content-type", "text/plain")
            .body("{}")
            .send()
            .unwrap(),
        415,
        "text/plain",
    );
    // the request head's bounds (431, 414) are the server's, with problem+json
    let mut many = get("/healthz");
    for i in 0..150 {
        many = many.header(format!("x-h{i}"), "v");
    }
    assert_problem(many.send().unwrap(), 431, "at most 100 fields");
    assert_problem(
        get("/healthz").header("x-big", "v".repeat(70_000)).send().unwrap(),
        431,
        "at most 100 fields and 65536 bytes",
    );
    assert_problem(
        get(&format!("/v1/jobs/{}", "a".repeat(10_000))).send().unwrap(),
        414,
        "at most 8192",
    );
    // beyond hyper's own bound the status is still 431, from hyper itself
    let mut flood = get("/healthz");
    for i in 0..600 {
        flood = flood.header(format!("x-h{i}"), "v");
    }
    assert_eq!(flood.send().unwrap().status(), 431);
    // and the server still answers
    assert_eq!(get("/healthz").send().unwrap().status(), 200);
    server.stop().unwrap();
}

both_backends!(
    a_large_result_is_stored_in_chunks_and_streamed_byte_for_byte,
    refused_inputs_name_the_problem_and_store_nothing,
    file_import_jobs_run_over_http,
    a_result_that_cannot_be_stored_fails_the_job_once_with_the_reason,
    idle_and_slow_connections_are_closed_and_health_still_answers,
    a_run_over_max_job_seconds_fails_with_that_reason,
    submit_wait_survives_a_server_restart,
    a_cancel_is_seen_inside_the_modes_stage,
    a_job_over_the_memory_bound_is_refused_with_the_estimate,
);
