import socket, subprocess, sys, time, os, statistics, resource
resource.setrlimit(resource.RLIMIT_NOFILE, (8192, resource.getrlimit(resource.RLIMIT_NOFILE)[1]))
# Run from the repository root after `cargo build --release`: python3 benches/idle_connections.py
db = "/tmp/homogenizer-idle.db"
for f in [db, db+"-wal", db+"-shm"]:
    try: os.remove(f)
    except FileNotFoundError: pass
p = subprocess.Popen(["target/release/homogenizer","serve","--bind","127.0.0.1:0","--database",db,"--header-timeout","30"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, env=dict(os.environ, RUST_LOG="error"))
line = p.stdout.readline().decode().strip()
host, port = line.split("http://")[1].split(":")
port = int(port)
time.sleep(0.5)
def healthz():
    t = time.perf_counter()
    s = socket.create_connection((host, port), timeout=10)
    s.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
    data = b""
    while True:
        b = s.recv(4096)
        if not b: break
        data += b
    s.close()
    assert data.startswith(b"HTTP/1.1 200"), data[:80]
    return (time.perf_counter() - t) * 1e3
idle = []
for i in range(2000):
    s = socket.create_connection((host, port))
    if i % 2: s.sendall(b"GET /healthz HT")
    idle.append(s)
time.sleep(0.5)
lat = sorted(healthz() for _ in range(200))
print(f"2000 idle connections open: /healthz n=200 p50 {statistics.median(lat):.2f} ms, p99 {lat[197]:.2f} ms, max {lat[-1]:.2f} ms")
for s in idle: s.close()
p.terminate(); p.wait()
