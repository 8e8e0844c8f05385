//! The HTTP job service over real HTTP on loopback: an in-process server on
//! port 0, and `homogenizer serve` subprocesses where a process must die.

mod service_common;

use std::collections::{BTreeSet, HashSet};
use std::process::Command;
use std::time::Duration;

use homogenizer::service::http::routes;
use serde_json::{Value, json};
use service_common::*;

/// Results equal except what legitimately differs between two runs:
/// `timings_s` (wall times) and the cache diagnostics (`cache_hit`, `cache_key`).
fn comparable(mut result: Value) -> Value {
    let obj = result.as_object_mut().unwrap();
    obj.remove("timings_s");
    let diag = obj.get_mut("diagnostics").unwrap().as_object_mut().unwrap();
    diag.remove("cache_hit");
    diag.remove("cache_key");
    result
}

fn the_whole_lifecycle_gives_the_cli_result(backend: Backend) {
    let server = Server::start(backend, |c| {
        c.workers = 1;
        c.threads = Some(2);
    });
    let c = client();
    let job = small_job();

    // the first (slow) job keeps the worker busy, so the second is queued while we subscribe
    let first = post_job(&c, &server.url("/v1/jobs"), &slow_job());
    assert_eq!(first.status(), 202);
    let first: Value = first.json().unwrap();
    let r = post_job(&c, &server.url("/v1/jobs"), &job);
    assert_eq!(r.status(), 202);
    let location = r.headers()["location"].to_str().unwrap().to_string();
    let accepted: Value = r.json().unwrap();
    assert_schema("JobStatus", &accepted);
    let id = accepted["id"].as_str().unwrap().to_string();
    assert_eq!(location, format!("/v1/jobs/{id}"));
    assert_eq!(uuid::Uuid::parse_str(&id).unwrap().get_version_num(), 4);
    assert!(matches!(accepted["status"].as_str(), Some("queued" | "running")));

    // events until the stream ends (after the job event of the finished job)
    let events = c.get(server.url(&format!("/v1/jobs/{id}/events"))).send().unwrap();
    assert_eq!(events.status(), 200);
    assert!(
        events.headers()["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/event-stream")
    );
    let text = events.text().unwrap();
    let parsed = sse_events(&text);
    assert_eq!(parsed.first().unwrap().0, "job", "{text}");
    let (last_kind, last) = parsed.last().unwrap();
    assert_eq!(last_kind, "job");
    assert_eq!(last["status"], "succeeded", "{text}");
    for (kind, data) in &parsed {
        match kind.as_str() {
            "job" => assert_schema("JobStatus", data),
            "progress" => assert_schema("ProgressEvent", data),
            other => panic!("unexpected event {other}"),
        }
    }
    let stages: BTreeSet<&str> = parsed
        .iter()
        .filter(|(k, _)| k == "progress")
        .map(|(_, d)| d["stage"].as_str().unwrap())
        .collect();
    assert!(
        stages.contains("fem") && stages.contains("fit"),
        "stages seen: {stages:?}"
    );

    let status = get_json(&c, &server.url(&format!("/v1/jobs/{id}")));
    assert_schema("JobStatus", &status);
    assert_eq!(status["status"], "succeeded");
    assert_eq!(status["progress"], 1.0);
    assert_eq!(status["attempts"], 1);
    assert!(status["timings"]["stages"]["total"].as_f64().unwrap() > 0.0);
    assert!(status["finished_at"].as_str().unwrap() >= status["created_at"].as_str().unwrap());

    let result: Value = c
        .get(server.url(&format!("/v1/jobs/{id}/result")))
        .send()
        .unwrap()
        .json()
        .unwrap();
    assert_schema("Result", &result);

    // the CLI on the same job
    let dir = TempDir::new("cli");
    let job_file = dir.path().join("job.json");
    let out = dir.path().join("result.json");
    std::fs::write(&job_file, job.to_string()).unwrap();
    let run = Command::new(env!("CARGO_BIN_EXE_homogenizer"))
        .arg("run")
        .arg(&job_file)
        .arg("--out")
        .arg(&out)
        .arg("--quiet")
        .status()
        .unwrap();
    assert!(run.success());
    let cli: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(comparable(result), comparable(cli));

    // the list: newest first, paginated
    let page = get_json(&c, &server.url("/v1/jobs?limit=1"));
    assert_schema("JobList", &page);
    assert_eq!(page["jobs"][0]["id"], id.as_str());
    let cursor = page["next_cursor"].as_str().unwrap();
    let page2 = get_json(&c, &server.url(&format!("/v1/jobs?limit=1&cursor={cursor}")));
    assert_eq!(page2["jobs"][0]["id"], first["id"]);
    assert!(page2["next_cursor"].is_null());
    let succeeded = get_json(&c, &server.url("/v1/jobs?status=succeeded"));
    assert_eq!(succeeded["jobs"].as_array().unwrap().len(), 2);
    assert_eq!(get_json(&c, &server.url("/v1/jobs?status=queued"))["jobs"], json!([]));

    // an idempotency key returns the job it created
    let keyed = |k: &str| {
        c.post(server.url("/v1/jobs"))
            .header("idempotency-key", k)
            .json(&job)
            .send()
            .unwrap()
    };
    let a = keyed("build-42");
    assert_eq!(a.status(), 202);
    let a: Value = a.json().unwrap();
    let b = keyed("build-42");
    assert_eq!(b.status(), 200);
    assert_eq!(b.json::<Value>().unwrap()["id"], a["id"]);
    // the same key for another job is refused, naming the job it created
    let mut other = job.clone();
    other["method"]["modes"] = json!(5);
    let reused = c
        .post(server.url("/v1/jobs"))
        .header("idempotency-key", "build-42")
        .json(&other)
        .send()
        .unwrap();
    let problem = assert_problem(reused, 422, a["id"].as_str().unwrap());
    assert_eq!(problem["type"], "/problems/idempotency-key-reused");
    wait_for(
        &c,
        &server.url(&format!("/v1/jobs/{}", a["id"].as_str().unwrap())),
        Duration::from_secs(60),
        terminal,
    );
    assert_eq!(
        get_json(&c, &server.url("/v1/jobs"))["jobs"].as_array().unwrap().len(),
        3
    );

    // the operational endpoints
    assert_eq!(get_json(&c, &server.url("/healthz"))["status"], "ok");
    assert_eq!(get_json(&c, &server.url("/readyz"))["status"], "ready");
    let metrics = c.get(server.url("/metrics")).send().unwrap().text().unwrap();
    for needle in [
        "homogenizer_queue_depth 0",
        "homogenizer_jobs{status=\"succeeded\"} 3",
        "homogenizer_stage_duration_seconds_count{stage=\"fit\"} 3",
        "homogenizer_jobs_finished_total{status=\"succeeded\"} 3",
    ] {
        assert!(metrics.contains(needle), "metrics lack {needle}:\n{metrics}");
    }
    server.stop().unwrap();
}

fn every_v1_route_needs_the_bearer_token(backend: Backend) {
    let server = Server::start(backend, |c| c.api_token = Some("s3cret-token".into()));
    let c = client();
    let some_id = uuid::Uuid::new_v4().to_string();
    let v1: Vec<_> = routes().into_iter().filter(|(_, p)| p.starts_with("/v1/")).collect();
    assert_eq!(v1.len(), 6);
    for (m, path) in v1 {
        let url = server.url(&path.replace("{id}", &some_id));
        for auth in [
            None,
            Some("Bearer wrong"),
            Some("Bearer s3cret-tokenX"),
            Some("s3cret-token"),
        ] {
            let mut r = c.request(m.clone(), &url).json(&small_job());
            if let Some(a) = auth {
                r = r.header("authorization", a);
            }
            let body = assert_problem(r.send().unwrap(), 401, "token");
            assert_eq!(body["type"], "/problems/unauthorized");
        }
        let ok = c
            .request(m.clone(), &url)
            .bearer_auth("s3cret-token")
            .json(&small_job())
            .send()
            .unwrap();
        assert_ne!(ok.status(), 401, "{m} {path}");
    }
    // open routes stay open
    assert_eq!(c.get(server.url("/healthz")).send().unwrap().status(), 200);
    assert_eq!(c.get(server.url("/metrics")).send().unwrap().status(), 200);
}

/// The job with `edit` applied to its JSON.
fn edited(edit: impl FnOnce(&mut Value)) -> Value {
    let mut job = small_job();
    edit(&mut job);
    job
}

fn bad_requests_are_problems_naming_the_problem_and_store_nothing(backend: Backend) {
    let server = Server::start(backend, |c| {
        c.max_body_bytes = 1 << 20;
        c.max_elements = 5000;
    });
    let c = client();
    let jobs = server.url("/v1/jobs");
    let raw = |body: &str| {
        c.post(&jobs)
            .header("content-type", "application/json")
            .body(body.to_string())
            .send()
            .unwrap()
    };
    let post = |job: &Value| post_job(&c, &jobs, job);
    let kinds = std::cell::Cell::new(0);
    let check = |r: reqwest::blocking::Response, status: u16, needle: &str| {
        assert_problem(r, status, needle);
        kinds.set(kinds.get() + 1);
    };

    // does not parse: 400
    check(raw("{\"fine_mesh\": "), 400, "EOF");
    check(raw("hello"), 400, "expected value");
    check(raw(""), 400, "body is empty");
    check(
        post(&edited(|j| j["fine_mesh"]["vertices"] = json!("many"))),
        400,
        "fine_mesh.vertices",
    );
    check(
        post(&edited(|j| j["fine_mesh"]["tets"][0] = json!([0, 1, 2]))),
        400,
        "fine_mesh.tets[0]",
    );
    check(
        post(&edited(|j| j["colour"] = json!("red"))),
        400,
        "unknown field `colour`",
    );
    check(
        post(&edited(|j| j["method"]["modez"] = json!(3))),
        400,
        "unknown field `modez`",
    );
    check(post(&edited(|j| j["method"]["name"] = json!("magic"))), 400, "magic");
    check(
        post(&edited(|j| {
            j.as_object_mut().unwrap().remove("fine_mesh").map(drop).unwrap()
        })),
        400,
        "missing field `fine_mesh`",
    );
    check(post(&edited(|j| j["method"]["modes"] = json!(-2))), 400, "method.modes");
    // parses, does not validate: 422 with every problem
    check(
        post(&edited(|j| {
            let t = j["fine_mesh"]["tets"][7].clone();
            j["fine_mesh"]["tets"][7] = json!([t[1], t[0], t[2], t[3]]);
        })),
        422,
        "fine_mesh.tets[7]: inverted tet",
    );
    check(
        post(&edited(|j| j["fine_mesh"]["tets"][3][2] = json!(100_000))),
        422,
        "fine_mesh.tets[3][2]",
    );
    check(
        post(&edited(|j| {
            let v = j["fine_mesh"]["tets"][5][0].clone();
            j["fine_mesh"]["tets"][5][1] = v;
        })),
        422,
        "appears twice",
    );
    check(
        post(&edited(|j| {
            let p = j["fine_mesh"]["vertices"][0].clone();
            j["fine_mesh"]["vertices"][1] = p.clone();
            j["fine_mesh"]["vertices"][2] = p.clone();
            j["fine_mesh"]["vertices"][3] = p;
        })),
        422,
        "degenerate tet",
    );
    check(
        post(&edited(
            |j| j["coarse_mesh"] = json!({"vertices": [[0,0,0],[1,0,0],[0,1,0],[0,0,1]], "tets": [[0,1,2,3]]}),
        )),
        422,
        "not both",
    );
    check(
        post(&edited(|j| {
            j.as_object_mut().unwrap().remove("coarse_grid").map(drop).unwrap()
        })),
        422,
        "give coarse_mesh or coarse_grid",
    );
    check(
        post(&edited(|j| j["coarse_grid"]["cells"] = json!([0, 1, 1]))),
        422,
        "coarse_grid.cells[0]",
    );
    check(
        post(&edited(|j| {
            j["fine_mesh"]["materials"][1]["poisson_ratio"] = json!(0.5)
        })),
        422,
        "fine_mesh.materials[1].poisson_ratio",
    );
    check(
        post(&edited(|j| {
            j["fine_mesh"]["materials"][0]["youngs_modulus"] = json!(-1.0)
        })),
        422,
        "fine_mesh.materials[0].youngs_modulus",
    );
    check(
        post(&edited(|j| j["fine_mesh"]["element_materials"][4] = json!(9))),
        422,
        "fine_mesh.element_materials[4]",
    );
    check(post(&edited(|j| j["method"]["modes"] = json!(0))), 422, "method.modes");
    check(
        post(&edited(|j| j["method"]["strain_levels"] = json!([0.1, 2.0]))),
        422,
        "method.strain_levels[1]",
    );
    check(
        post(&edited(|j| j["fixed"] = json!({"vertices": [3, 99999]}))),
        422,
        "fixed.vertices[1]",
    );
    check(
        post(&edited(|j| {
            j["fixed"] = json!({"box": {"min": [9, 9, 9], "max": [10, 10, 10]}})
        })),
        422,
        "contains no vertex",
    );
    // all problems listed at once
    let both = post(&edited(|j| {
        j["method"]["modes"] = json!(0);
        j["fine_mesh"]["materials"][0]["density"] = json!(0.0);
    }));
    let body = assert_problem(both, 422, "method.modes");
    assert_eq!(body["errors"].as_array().unwrap().len(), 2, "{body}");
    kinds.set(kinds.get() + 1);
    // server limits
    let big = serde_json::to_value(homogenizer::scenes::Scene::BarSwing.job_with_fine_cells([4, 4, 60])).unwrap();
    check(post(&big), 422, "accepts at most 5000");
    // its own client: the server answers 413 from Content-Length and closes
    // the connection, so the client may still be writing the refused body and
    // see a broken pipe instead of the answer; such a try is repeated
    let oversized = (0..10)
        .find_map(|_| {
            match client()
                .post(&jobs)
                .header("content-type", "application/json")
                .body(" ".repeat((1 << 20) + 1))
                .send()
            {
                Ok(r) => Some(r),
                Err(e) if e.is_request() => None,
                Err(e) => panic!("oversized body: {e}"),
            }
        })
        .expect("a 413 answer within 10 tries");
    check(oversized, 413, "limit of 1048576 bytes");
    check(
        c.post(&jobs)
            .header("content-type", "text/plain")
            .body("{}")
            .send()
            .unwrap(),
        415,
        "text/plain",
    );
    check(
        c.post(&jobs)
            .header("idempotency-key", "k".repeat(500))
            .json(&small_job())
            .send()
            .unwrap(),
        400,
        "Idempotency-Key",
    );
    // ids, pagination, routes
    let unknown = uuid::Uuid::new_v4();
    check(
        c.get(server.url(&format!("/v1/jobs/{unknown}"))).send().unwrap(),
        404,
        &unknown.to_string(),
    );
    check(
        c.get(server.url(&format!("/v1/jobs/{unknown}/result"))).send().unwrap(),
        404,
        &unknown.to_string(),
    );
    check(
        c.delete(server.url(&format!("/v1/jobs/{unknown}"))).send().unwrap(),
        404,
        &unknown.to_string(),
    );
    check(
        c.get(server.url(&format!("/v1/jobs/{unknown}/events"))).send().unwrap(),
        404,
        &unknown.to_string(),
    );
    check(
        c.get(server.url("/v1/jobs/not-a-uuid")).send().unwrap(),
        400,
        "not-a-uuid",
    );
    check(
        c.get(server.url("/v1/jobs?cursor=bogus")).send().unwrap(),
        400,
        "cursor",
    );
    check(c.get(server.url("/v1/jobs?limit=0")).send().unwrap(), 400, "limit");
    check(c.get(server.url("/v1/jobs?limit=ten")).send().unwrap(), 400, "limit");
    check(
        c.get(server.url("/v1/jobs?status=done")).send().unwrap(),
        400,
        "unknown status 'done'",
    );
    check(
        c.get(server.url("/v1/jobs?colour=red")).send().unwrap(),
        400,
        "unknown query parameter 'colour'",
    );
    check(
        c.get(server.url("/v1/nothing")).send().unwrap(),
        404,
        "no route GET /v1/nothing",
    );
    check(c.put(server.url("/v1/jobs")).send().unwrap(), 405, "PUT");
    assert!(kinds.get() >= 40, "{} kinds", kinds.get());

    // nothing stored, and the server still serves
    assert_eq!(get_json(&c, &server.url("/v1/jobs"))["jobs"], json!([]));
    let r = post(&small_job());
    assert_eq!(r.status(), 202);
    let id = r.json::<Value>().unwrap()["id"].as_str().unwrap().to_string();
    let done = wait_for(
        &c,
        &server.url(&format!("/v1/jobs/{id}")),
        Duration::from_secs(60),
        terminal,
    );
    assert_eq!(done["status"], "succeeded");
    server.stop().unwrap();
}

fn queued_and_running_jobs_can_be_cancelled(backend: Backend) {
    let server = Server::start(backend, |c| {
        c.workers = 1;
        c.threads = Some(2);
    });
    let c = client();
    let slow: Value = post_job(&c, &server.url("/v1/jobs"), &slow_job()).json().unwrap();
    let queued: Value = post_job(&c, &server.url("/v1/jobs"), &small_job()).json().unwrap();
    let (slow, queued) = (
        slow["id"].as_str().unwrap().to_string(),
        queued["id"].as_str().unwrap().to_string(),
    );
    let slow_url = server.url(&format!("/v1/jobs/{slow}"));
    let queued_url = server.url(&format!("/v1/jobs/{queued}"));

    // a queued job: no result yet (409), cancelled at once
    assert_problem(c.get(format!("{queued_url}/result")).send().unwrap(), 409, "is queued");
    let r = c.delete(&queued_url).send().unwrap();
    assert_eq!(r.status(), 200);
    let view: Value = r.json().unwrap();
    assert_schema("JobStatus", &view);
    assert_eq!(view["status"], "cancelled");

    // a running job: cancel once it is in a stage
    wait_for(&c, &slow_url, Duration::from_secs(60), |j| {
        j["status"] == "running" && !j["stage"].is_null()
    });
    let r = c.delete(&slow_url).send().unwrap();
    assert_eq!(r.status(), 202);
    let view: Value = r.json().unwrap();
    assert!(view["cancel_requested"].as_bool().unwrap());
    let done = wait_for(&c, &slow_url, Duration::from_secs(60), terminal);
    assert_eq!(done["status"], "cancelled", "{done}");
    assert_eq!(done["error"]["code"], "cancelled");
    assert!(
        done["error"]["message"].as_str().unwrap().contains("cancelled during"),
        "{done}"
    );
    assert_problem(c.get(format!("{slow_url}/result")).send().unwrap(), 409, "is cancelled");
    assert_problem(c.delete(&slow_url).send().unwrap(), 409, "only queued or running");

    let queued_view = get_json(&c, &queued_url);
    assert_eq!(queued_view["attempts"], 0, "a cancelled queued job never ran");
    assert_eq!(queued_view["status"], "cancelled");
    server.stop().unwrap();
}

fn a_killed_server_recovers_its_jobs_and_keeps_its_results(backend: Backend) {
    let dir = TempDir::new("crash");
    let db = fresh_database(backend, dir.path());
    let c = client();
    // a killed server's running job waits for its lease to expire (2 s here)
    let args = ["--workers", "1", "--threads", "2", "--lease-seconds", "2"];

    let server = Process::start(&db, &args);
    let done: Value = post_job(&c, &server.url("/v1/jobs"), &small_job()).json().unwrap();
    let done_id = done["id"].as_str().unwrap().to_string();
    wait_for(
        &c,
        &server.url(&format!("/v1/jobs/{done_id}")),
        Duration::from_secs(60),
        terminal,
    );
    let stored = c
        .get(server.url(&format!("/v1/jobs/{done_id}/result")))
        .send()
        .unwrap()
        .text()
        .unwrap();
    let slow: Value = post_job(&c, &server.url("/v1/jobs"), &slow_job()).json().unwrap();
    let slow_id = slow["id"].as_str().unwrap().to_string();
    wait_for(
        &c,
        &server.url(&format!("/v1/jobs/{slow_id}")),
        Duration::from_secs(60),
        |j| j["status"] == "running",
    );
    server.kill9();

    // restarted on the same database: the job runs again and completes
    let server = Process::start(
        &db,
        &[
            "--workers",
            "1",
            "--threads",
            "2",
            "--grace-period",
            "0",
            "--lease-seconds",
            "1",
        ],
    );
    let job = wait_for(
        &c,
        &server.url(&format!("/v1/jobs/{slow_id}")),
        Duration::from_secs(120),
        terminal,
    );
    assert_eq!(job["status"], "succeeded", "{job}");
    assert_eq!(job["attempts"], 2);
    let result: Value = c
        .get(server.url(&format!("/v1/jobs/{slow_id}/result")))
        .send()
        .unwrap()
        .json()
        .unwrap();
    assert!(!result["elements"].as_array().unwrap().is_empty());
    let again = c
        .get(server.url(&format!("/v1/jobs/{done_id}/result")))
        .send()
        .unwrap()
        .text()
        .unwrap();
    assert_eq!(again, stored, "a stored result survives the crash byte for byte");

    // SIGTERM with no grace: the running job is re-queued, not counted as an attempt
    let slow2: Value = post_job(&c, &server.url("/v1/jobs"), &slow_job()).json().unwrap();
    let slow2_id = slow2["id"].as_str().unwrap().to_string();
    wait_for(
        &c,
        &server.url(&format!("/v1/jobs/{slow2_id}")),
        Duration::from_secs(60),
        |j| j["status"] == "running",
    );
    assert!(server.terminate(), "SIGTERM: a clean exit");
    let server = Process::start(&db, &["--workers", "1", "--grace-period", "0", "--lease-seconds", "2"]);
    let view = get_json(&c, &server.url(&format!("/v1/jobs/{slow2_id}")));
    assert!(matches!(view["status"].as_str(), Some("queued" | "running")), "{view}");
    assert!(view["attempts"].as_i64().unwrap() <= 1, "{view}");
    // killed while running again, restarted with an attempt limit of 1: it fails with a clear error
    wait_for(
        &c,
        &server.url(&format!("/v1/jobs/{slow2_id}")),
        Duration::from_secs(60),
        |j| j["status"] == "running",
    );
    server.kill9();
    let server = Process::start(&db, &["--workers", "1", "--max-attempts", "1", "--lease-seconds", "2"]);
    let failed = wait_for(
        &c,
        &server.url(&format!("/v1/jobs/{slow2_id}")),
        Duration::from_secs(60),
        terminal,
    );
    assert_eq!(failed["status"], "failed", "{failed}");
    assert_eq!(failed["error"]["code"], "too_many_attempts");
    assert!(failed["error"]["message"].as_str().unwrap().contains("not retried"));
    assert!(server.terminate());
}

fn concurrent_submissions_are_accepted_or_refused_and_none_is_lost_or_run_twice(backend: Backend) {
    let server = Server::start(backend, |c| {
        c.workers = 1;
        c.threads = Some(1);
        c.queue_capacity = 8;
        // one connection for 20 concurrent submitters and a worker: no
        // statement may need a second connection while it holds one
        c.database_connections = 1;
    });
    let url = server.url("/v1/jobs");
    let body = small_job().to_string();
    let answers: Vec<(u16, Option<String>, Option<String>)> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..20)
            .map(|_| {
                let (url, body) = (url.clone(), body.clone());
                s.spawn(move || {
                    let c = client();
                    (0..10)
                        .map(|_| {
                            let r = c
                                .post(&url)
                                .header("content-type", "application/json")
                                .body(body.clone())
                                .send()
                                .unwrap();
                            let status = r.status().as_u16();
                            let retry = r.headers().get("retry-after").map(|v| v.to_str().unwrap().to_string());
                            let v: Value = r.json().unwrap();
                            (status, v["id"].as_str().map(str::to_string), retry)
                        })
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        handles.into_iter().flat_map(|h| h.join().unwrap()).collect()
    });
    assert_eq!(answers.len(), 200);
    let accepted: HashSet<String> = answers
        .iter()
        .filter(|a| a.0 == 202)
        .map(|a| a.1.clone().unwrap())
        .collect();
    let refused = answers.iter().filter(|a| a.0 == 429).count();
    assert_eq!(accepted.len() + refused, 200, "every answer is 202 or 429");
    assert_eq!(
        accepted.len(),
        answers.iter().filter(|a| a.0 == 202).count(),
        "ids are unique"
    );
    assert!(
        answers.iter().filter(|a| a.0 == 429).all(|a| a.2.is_some()),
        "429 has Retry-After"
    );
    assert!(
        accepted.len() >= 8 && refused > 0,
        "accepted {}, refused {refused}",
        accepted.len()
    );

    let c = client();
    let mut stored = HashSet::new();
    let mut cursor = String::new();
    loop {
        let page = get_json(&c, &server.url(&format!("/v1/jobs?limit=100{cursor}")));
        for j in page["jobs"].as_array().unwrap() {
            let id = j["id"].as_str().unwrap().to_string();
            let j = wait_for(
                &c,
                &server.url(&format!("/v1/jobs/{id}")),
                Duration::from_secs(120),
                terminal,
            );
            assert_eq!(j["status"], "succeeded", "{j}");
            assert_eq!(j["attempts"], 1, "run exactly once: {j}");
            stored.insert(id);
        }
        match page["next_cursor"].as_str() {
            Some(next) => cursor = format!("&cursor={next}"),
            None => break,
        }
    }
    assert_eq!(stored, accepted, "the stored jobs are exactly the accepted ones");
    let metrics = c.get(server.url("/metrics")).send().unwrap().text().unwrap();
    assert!(metrics.contains(&format!(
        "homogenizer_jobs_finished_total{{status=\"succeeded\"}} {}",
        accepted.len()
    )));
    assert!(metrics.contains(&format!("homogenizer_queue_full_total {refused}")));
    server.stop().unwrap();
}

fn the_routes_and_openapi_yaml_agree(backend: Backend) {
    let spec = spec();
    let mut in_spec = BTreeSet::new();
    for (path, item) in spec["paths"].as_object().unwrap() {
        for method in item.as_object().unwrap().keys() {
            if ["get", "post", "put", "delete", "patch"].contains(&method.as_str()) {
                in_spec.insert((method.to_uppercase(), path.clone()));
            }
        }
    }
    // the table the router is folded from (router.rs adds no route elsewhere)
    let in_router: BTreeSet<(String, String)> = routes().iter().map(|(m, p)| (m.to_string(), p.to_string())).collect();
    assert_eq!(in_spec, in_router, "openapi.yaml vs the router's table");
    let router_rs =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/src/service/http/router.rs")).unwrap();
    assert_eq!(
        router_rs.matches(".route(").count(),
        1,
        "router.rs adds routes only by folding its table"
    );

    // and the router serves each of them (no fallback 404/405), and
    // answers 405 to the methods the spec does not declare on a path
    let server = Server::start(backend, |_| {});
    let c = client();
    let id = uuid::Uuid::new_v4().to_string();
    for (path, _) in spec["paths"].as_object().unwrap() {
        for method in ["GET", "POST", "PUT", "DELETE", "PATCH"] {
            if in_spec.contains(&(method.to_string(), path.clone())) {
                continue;
            }
            let m = reqwest::Method::from_bytes(method.as_bytes()).unwrap();
            let r = c.request(m, server.url(&path.replace("{id}", &id))).send().unwrap();
            assert_eq!(r.status(), 405, "{method} {path} is not in openapi.yaml");
        }
    }
    for (m, path) in routes() {
        let method = m.as_str().to_string();
        let r = c
            .request(m, server.url(&path.replace("{id}", &id)))
            .json(&small_job())
            .send()
            .unwrap();
        let status = r.status().as_u16();
        let body: Value = r.json().unwrap_or(Value::Null);
        assert!(
            !matches!(
                body["type"].as_str(),
                Some("/problems/no-such-route" | "/problems/method-not-allowed")
            ),
            "{method} {path}: {status} {body}"
        );
        // every status code a route answers is declared for it
        let declared = &spec["paths"][path][method.to_lowercase()]["responses"];
        assert!(
            declared.get(status.to_string()).is_some(),
            "{method} {path} answered {status}, not in openapi.yaml"
        );
    }
    // the submitted job of the spec's example validates as a Job input
    assert_schema("Job", &small_job());
}

fn submit_status_and_fetch_commands_talk_to_the_server(backend: Backend) {
    let server = Server::start(backend, |c| c.api_token = Some("tok".into()));
    let dir = TempDir::new("submit");
    let job = dir.path().join("job.json");
    let out = dir.path().join("result.json");
    std::fs::write(&job, small_job().to_string()).unwrap();
    let exe = env!("CARGO_BIN_EXE_homogenizer");
    let run = Command::new(exe)
        .args([
            "submit",
            job.to_str().unwrap(),
            "--server",
            &server.base,
            "--token",
            "tok",
            "--wait",
            "--quiet",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let result: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_schema("Result", &result);

    let list = Command::new(exe)
        .args(["submit", job.to_str().unwrap(), "--server", &server.base])
        .output()
        .unwrap();
    assert_eq!(list.status.code(), Some(2), "no token: refused as input error");
    assert!(String::from_utf8_lossy(&list.stderr).contains("401"));

    let c = client();
    let jobs = c
        .get(server.url("/v1/jobs"))
        .bearer_auth("tok")
        .send()
        .unwrap()
        .json::<Value>()
        .unwrap();
    let id = jobs["jobs"][0]["id"].as_str().unwrap();
    let status = Command::new(exe)
        .args(["status", id, "--server", &server.base])
        .env("HOMOGENIZER_API_TOKEN", "tok")
        .output()
        .unwrap();
    assert!(status.status.success());
    let view: Value = serde_json::from_slice(&status.stdout).unwrap();
    assert_eq!(view["status"], "succeeded");
    let fetch = Command::new(exe)
        .args(["fetch", id, "--server", &server.base, "--token", "tok"])
        .output()
        .unwrap();
    assert!(fetch.status.success());
    let fetched: Value = serde_json::from_slice(&fetch.stdout).unwrap();
    assert_eq!(fetched, result);
}

/// `method.target` over HTTP: the worker runs the planner, and the stored
/// result is its choice with `diagnostics.plan`.
fn a_target_job_returns_the_planners_choice(backend: Backend) {
    let server = Server::start(backend, |c| c.workers = 1);
    let c = client();
    let mut job = small_job();
    job["method"]["target"] = json!({"freq_err": 0.5});
    let (id, done) = submit_and_wait(&c, |p| server.url(p), &job, Duration::from_secs(120));
    assert_eq!(done["status"], "succeeded", "{done}");
    let result = get_json(&c, &server.url(&format!("/v1/jobs/{id}/result")));
    assert_schema("Result", &result);
    let plan = &result["diagnostics"]["plan"];
    assert_eq!(plan["met"], true, "{plan}");
    let chosen = &plan["candidates"][plan["chosen"].as_u64().unwrap() as usize];
    assert_eq!(
        result["elements"].as_array().unwrap().len() as u64,
        chosen["coarse_elements"].as_u64().unwrap()
    );
    assert!(chosen["freq_err_max"].as_f64().unwrap() <= 0.5);
}

/// A band that holds no mode is only known once the fine modal analysis
/// has run (the spectrum is what the band is compared with), so it cannot
/// be a 422 at submission: the job fails once, not retried, with
/// `invalid_job` naming the field and the lowest mode's frequency.
fn a_band_with_no_mode_fails_once_naming_the_field(backend: Backend) {
    let server = Server::start(backend, |c| c.workers = 1);
    let c = client();
    let mut job = small_job();
    job["method"]["max_frequency_hz"] = json!(1e-3);
    let (_, done) = submit_and_wait(&c, |p| server.url(p), &job, Duration::from_secs(120));
    assert_eq!(done["status"], "failed", "{done}");
    assert_eq!(done["error"]["code"], "invalid_job", "{done}");
    let message = done["error"]["message"].as_str().unwrap();
    assert!(
        message.contains("method.max_frequency_hz") && message.contains("lowest elastic mode is at"),
        "{message}"
    );
    assert_eq!(done["attempts"], 1, "an input error is not retried: {done}");
}

both_backends!(
    a_band_with_no_mode_fails_once_naming_the_field,
    a_target_job_returns_the_planners_choice,
    the_whole_lifecycle_gives_the_cli_result,
    every_v1_route_needs_the_bearer_token,
    bad_requests_are_problems_naming_the_problem_and_store_nothing,
    queued_and_running_jobs_can_be_cancelled,
    a_killed_server_recovers_its_jobs_and_keeps_its_results,
    concurrent_submissions_are_accepted_or_refused_and_none_is_lost_or_run_twice,
    the_routes_and_openapi_yaml_agree,
    submit_status_and_fetch_commands_talk_to_the_server,
);

/// The TLS-only test PostgreSQL server's URL (`.ci/postgres --tls`:
/// `sslmode=verify-full&sslrootcert=<its CA>`); `None` (with a note) when
/// none is configured and none is required.
fn postgres_tls_server() -> Option<String> {
    match std::env::var("HOMOGENIZER_TEST_POSTGRES_TLS") {
        Ok(url) if !url.is_empty() => Some(url),
        _ => {
            assert!(
                std::env::var("HOMOGENIZER_REQUIRE_POSTGRES_TLS").as_deref() != Ok("1"),
                "HOMOGENIZER_REQUIRE_POSTGRES_TLS=1 but HOMOGENIZER_TEST_POSTGRES_TLS is not set (start one: .ci/postgres --tls)"
            );
            eprintln!(
                "skipped: no TLS PostgreSQL (set HOMOGENIZER_TEST_POSTGRES_TLS=$(.ci/postgres --tls) to run this test)"
            );
            None
        }
    }
}

/// TLS to PostgreSQL (issue 17): a server that takes TLS connections only,
/// its certificate signed by a test CA, is reached with
/// `sslmode=verify-full` and that CA as `--database-ca-file`, and a job runs
/// end to end. A plain connection is refused (so the service's was TLS), and
/// so is verify-full against the public roots (so the certificate is checked).
#[test]
fn postgres_over_tls_with_verify_full_runs_a_job() {
    use homogenizer::service::store::Store;
    let Some(tls) = postgres_tls_server() else { return };
    let mut url = url::Url::parse(&tls).unwrap();
    let pairs: Vec<(String, String)> = url.query_pairs().into_owned().collect();
    let ca = pairs
        .iter()
        .find(|(k, _)| k == "sslrootcert")
        .map(|(_, v)| v.clone())
        .expect("HOMOGENIZER_TEST_POSTGRES_TLS names its CA as sslrootcert");
    url.set_path(&format!("/hz_tls_{}", uuid::Uuid::new_v4().simple()));
    let with_ca = url.to_string();
    let set_query = |url: &mut url::Url, keep: &dyn Fn(&str) -> bool, extra: &[(&str, &str)]| {
        let kept: Vec<&(String, String)> = pairs.iter().filter(|(k, _)| keep(k)).collect();
        let mut q = url.query_pairs_mut();
        q.clear();
        for (k, v) in kept {
            q.append_pair(k, v);
        }
        for (k, v) in extra {
            q.append_pair(k, v);
        }
    };
    let mut without_ca = url.clone();
    set_query(&mut without_ca, &|k| k != "sslrootcert", &[]);
    let mut plain = url.clone();
    set_query(
        &mut plain,
        &|k| k != "sslrootcert" && k != "sslmode",
        &[("sslmode", "disable")],
    );
    create_database(&with_ca);
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    for (what, refused) in [
        ("a plain connection", plain.as_str()),
        ("verify-full against the public roots", without_ca.as_str()),
    ] {
        if let Ok(store) = runtime.block_on(Store::open(refused)) {
            runtime.block_on(store.close());
            panic!("{what} to the TLS-only test server was accepted: {refused}");
        }
    }

    let server = Server::start_on(TempDir::new("tls"), without_ca.as_str(), |c| {
        c.database_ca_file = Some(ca.clone().into());
        c.workers = 1;
        c.threads = Some(2);
    });
    let c = client();
    let (id, done) = submit_and_wait(&c, |p| server.url(p), &small_job(), Duration::from_secs(120));
    assert_eq!(done["status"], "succeeded", "{done}");
    let result = c.get(server.url(&format!("/v1/jobs/{id}/result"))).send().unwrap();
    assert_eq!(result.status(), 200);
    let result: Value = result.json().unwrap();
    assert!(!result["elements"].as_array().unwrap().is_empty());
    server.stop().unwrap();
}
