# Peak RSS of `homogenizer serve` while N clients download one large result at once
# (issue 14: results are streamed). The result is written into the SQLite store directly,
# whole (as before migration 0003) or in 1 MiB chunks (as the worker writes it now).
# Run from the repository root after `cargo build --release`:
#   python3 benches/result_downloads.py target/release/homogenizer chunked 225 8
import os, sqlite3, subprocess, sys, time, threading, urllib.request
binary, mode, mb, n = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
db = f"/tmp/rss-{mode}.db"
for f in [db, db + "-wal", db + "-shm"]:
    if os.path.exists(f): os.remove(f)
p = subprocess.Popen([binary, "serve", "--bind", "127.0.0.1:0", "--database", db, "--role", "api"],
                     stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, env=dict(os.environ, RUST_LOG="error"))
base = p.stdout.readline().decode().strip().split()[-1]
base = base[base.index("http://"):]
time.sleep(0.5)
jid = "00000000-0000-4000-8000-0000000000aa"
piece = ('{"x":' + "1.2345678901234567," * 50 + '0}\n')
result = '{"elements":[' + ",".join([piece] * (mb * 1024 * 1024 // len(piece))) + "]}"
con = sqlite3.connect(db)
now = int(time.time() * 1000)
con.execute("INSERT INTO jobs (id, status, job, created_at, updated_at) VALUES (?, 'succeeded', '{}', ?, ?)", (jid, now, now))
if mode == "whole":
    con.execute("INSERT INTO results (job_id, result) VALUES (?, ?)", (jid, result))
else:
    c = 1 << 20
    chunks = [result[i:i + c] for i in range(0, len(result), c)]
    con.execute("INSERT INTO results (job_id, result, chunks, bytes) VALUES (?, '', ?, ?)", (jid, len(chunks), len(result)))
    con.executemany("INSERT INTO result_chunks (job_id, seq, data) VALUES (?, ?, ?)", [(jid, k, d) for k, d in enumerate(chunks)])
con.commit(); con.close()
del result
def rss(field):
    for line in open(f"/proc/{p.pid}/status"):
        if line.startswith(field): return int(line.split()[1]) / 1024
before = rss("VmRSS")
sizes = []
def download():
    with urllib.request.urlopen(f"{base}/v1/jobs/{jid}/result") as r:
        total = 0
        while True:
            b = r.read(1 << 16)
            if not b: break
            total += len(b)
        sizes.append(total)
t = time.time()
threads = [threading.Thread(target=download) for _ in range(n)]
for th in threads: th.start()
for th in threads: th.join()
el = time.time() - t
print(f"{binary} {mode}: result {sizes[0]/1e6:.0f} MB x {n} downloads in {el:.1f} s; server RSS before {before:.0f} MiB, peak {rss('VmHWM'):.0f} MiB; all complete: {len(set(sizes)) == 1 and len(sizes) == n}")
p.terminate(); p.wait()
