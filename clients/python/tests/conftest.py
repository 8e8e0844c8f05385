"""Fixtures: the built `homogenizer` binary (HOMOGENIZER_BIN, set by
tests/python_client.rs, else target/release/homogenizer of this checkout),
a server started on loopback per test (its own SQLite file), and a tiny job
made from tests/data with the binary's own `homogenizer job`."""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
from pathlib import Path
from typing import Callable, Iterator, List, Optional

import pytest

REPO = Path(__file__).resolve().parents[3]
TOKEN = "test-token-7c1e"
REQUIRE = os.environ.get("HOMOGENIZER_REQUIRE_PYTHON") == "1"


def need(module: str):
    """The module, or a skip (a failure when HOMOGENIZER_REQUIRE_PYTHON=1)."""
    try:
        return __import__(module)
    except ImportError:
        if REQUIRE:
            raise
        pytest.skip(f"{module} is not installed")


@pytest.fixture(scope="session")
def binary() -> Path:
    path = Path(os.environ.get("HOMOGENIZER_BIN") or REPO / "target" / "release" / "homogenizer")
    if not path.is_file():
        if REQUIRE:
            pytest.fail(f"no homogenizer binary at {path}")
        pytest.skip(f"no homogenizer binary at {path} (cargo build --release, or set HOMOGENIZER_BIN)")
    return path


class Server:
    """One `homogenizer serve` process; `restart()` starts it again on the
    same port and database (what a deploy or a crash does)."""

    def __init__(self, binary: Path, workdir: Path, role: str) -> None:
        self.binary = binary
        self.workdir = workdir
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.role = role
        self.database = workdir / "jobs.db"
        self.token_file = workdir / "token"
        self.token_file.write_text(TOKEN)
        self.port = 0
        self.proc: Optional[subprocess.Popen] = None
        self.logs: List[Path] = []

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self, role: Optional[str] = None) -> "Server":
        if role is not None:
            self.role = role
        log = self.workdir / f"server-{len(self.logs)}.log"
        self.logs.append(log)
        # the cargo-test environment's RUST_LOG etc. would only make noise
        env = {k: v for k, v in os.environ.items() if not k.startswith("HOMOGENIZER_")}
        self.proc = subprocess.Popen(
            [
                str(self.binary), "serve",
                "--bind", f"127.0.0.1:{self.port}",
                "--database", str(self.database),
                "--role", self.role,
                "--workers", "1", "--threads", "1",
                "--cache", "none",
                "--grace-period", "0",
                "--poll-interval-ms", "50",
                "--api-token-file", str(self.token_file),
            ],
            stdout=subprocess.PIPE,
            stderr=log.open("wb"),
            env=env,
            cwd=self.workdir,
        )
        assert self.proc.stdout is not None
        ready, _, _ = select.select([self.proc.stdout], [], [], 30)
        line = self.proc.stdout.readline().decode() if ready else ""
        if not line.startswith("listening on http://"):
            self.proc.kill()
            raise RuntimeError(f"server did not start: {line!r}; log:\n{log.read_text()}")
        self.port = int(line.strip().rsplit(":", 1)[1])
        return self

    def stop(self, sig: int = signal.SIGTERM) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.proc = None

    def restart(self, role: Optional[str] = None) -> "Server":
        self.stop()
        return self.start(role)


@pytest.fixture
def start_server(binary: Path, tmp_path: Path) -> Iterator[Callable[..., Server]]:
    """start_server(role="all" | "api"): a server for this test, stopped after it."""
    servers: List[Server] = []

    def start(role: str = "all") -> Server:
        server = Server(binary, tmp_path / f"s{len(servers)}", role)
        servers.append(server)
        return server.start()

    yield start
    for s in servers:
        s.stop()


@pytest.fixture
def server(start_server: Callable[..., Server]) -> Server:
    return start_server("all")


@pytest.fixture(scope="session")
def tiny_job(binary: Path) -> dict:
    """Vega's beam3 (208 vertices, 450 tets, the ends fixed by its .bou)
    onto a 1x4x1 grid (it lies along y), 4 modes: a second or less per run."""
    beam = REPO / "tests" / "data" / "vega" / "beam3"
    out = subprocess.run(
        [
            str(binary), "job",
            "--fine", str(beam / "beam3_tet.veg"),
            "--fixed", str(beam / "beam3.bou"),
            "--coarse-grid", "1x4x1",
            "--modes", "4",
        ],
        check=True,
        capture_output=True,
    )
    return json.loads(out.stdout)
