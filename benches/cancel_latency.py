"""How long a DELETE and a SIGTERM take to stop a 104k-tet job in each stage.

Run from the repository root after `cargo build --release`:
    python3 benches/cancel_latency.py [NXxNYxNZ]   (default 16x16x68: 104 448 tets)
Per stage: a fresh server (no fine cache, so every stage runs), the job,
the request 0.1 s into the stage (the modes stage starts with its
factorisation, the fit with the harmonic system's), and the time until
the job is cancelled (DELETE) or the process has exited (SIGTERM with
--grace-period 0.5; the job goes back to the queue).
"""
import json, os, signal, subprocess, sys, tempfile, time, urllib.request

cells = sys.argv[1] if len(sys.argv) > 1 else "16x16x68"
BIN = "target/release/homogenizer"
job = subprocess.run([BIN, "example", "bar-swing", "--fine-cells", cells], check=True, capture_output=True).stdout
STAGES = ["fem", "modes", "derivatives", "overlaps", "fit", "correction"]


def request(method, url, body=None):
    req = urllib.request.Request(url, data=body, method=method, headers={"content-type": "application/json"})
    with urllib.request.urlopen(req, timeout=60) as r:
        return json.loads(r.read())


def start(db):
    p = subprocess.Popen([BIN, "serve", "--bind", "127.0.0.1:0", "--database", db, "--cache", "none",
                          "--threads", "2", "--progress-interval-ms", "50", "--grace-period", "0.5"],
                         stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, env=dict(os.environ, RUST_LOG="error"))
    base = p.stdout.readline().decode().split()[-1]
    return p, base


def into_stage(base, stage):
    jid = request("POST", f"{base}/v1/jobs", job)["id"]
    url = f"{base}/v1/jobs/{jid}"
    while True:
        j = request("GET", url)
        if j["status"] in ("succeeded", "failed", "cancelled"):
            raise SystemExit(f"the job ended before {stage}: {j}")
        if j.get("stage") == stage:
            break
        time.sleep(0.01)
    time.sleep(0.1)
    return url


for stage in STAGES:
    with tempfile.TemporaryDirectory() as d:
        p, base = start(os.path.join(d, "jobs.db"))
        url = into_stage(base, stage)
        t = time.perf_counter()
        request("DELETE", url)
        while request("GET", url)["status"] != "cancelled":
            time.sleep(0.01)
        delete_s = time.perf_counter() - t
        url = into_stage(base, stage)
        t = time.perf_counter()
        p.send_signal(signal.SIGTERM)
        p.wait()
        term_s = time.perf_counter() - t
        print(f"{cells} {stage:12s} DELETE -> cancelled {delete_s:6.2f} s   SIGTERM (grace 0.5 s) -> exit {term_s:6.2f} s", flush=True)
