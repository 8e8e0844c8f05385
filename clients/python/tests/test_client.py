"""The client against a real `homogenizer serve` on loopback."""

from __future__ import annotations

import copy
import signal
import threading
import time
from typing import Any, Dict, List, Tuple

import pytest

from conftest import TOKEN
from homogenizer_client import ApiError, Client, JobFailed, ServerUnreachable

Events = List[Tuple[str, Dict[str, Any]]]


def client(server, **kwargs) -> Client:
    return Client(server.url, token=TOKEN, **kwargs)


def test_submit_waits_for_the_result(server, tiny_job):
    events: Events = []
    with client(server) as api:
        result = api.submit(tiny_job, on_event=lambda kind, data: events.append((kind, data)))
    assert len(result["elements"]) == len(result["coarse_mesh"]["tets"]) > 0
    assert len(result["modes"]["frequencies_hz"]) == tiny_job["method"]["modes"]
    statuses = [data["status"] for kind, data in events if kind == "job"]
    assert statuses[0] == "queued" and statuses[-1] == "succeeded"
    stages = {data["stage"] for kind, data in events if kind == "progress"}
    assert "modes" in stages, f"progress events of the stream: {stages}"


def test_submit_without_wait_then_status_and_result(server, tiny_job):
    with client(server) as api:
        accepted = api.submit(tiny_job, wait=False)
        assert accepted["status"] in ("queued", "running")
        final = api.wait(accepted["id"])
        assert final["status"] == "succeeded"
        assert api.status(accepted["id"])["status"] == "succeeded"
        assert api.result(accepted["id"])["coarse_mesh"]["tets"]
        assert accepted["id"] in [j["id"] for j in api.jobs(status="succeeded", page_size=1)]


def test_idempotency_key_gives_the_same_job(start_server, tiny_job):
    server = start_server("api")  # no workers: the jobs stay queued
    with client(server) as api:
        first = api.submit(tiny_job, wait=False, idempotency_key="asset-42")
        again = api.submit(tiny_job, wait=False, idempotency_key="asset-42")
        other = api.submit(tiny_job, wait=False)
        assert again["id"] == first["id"] != other["id"]
        changed = copy.deepcopy(tiny_job)
        changed["method"]["modes"] = 3
        with pytest.raises(ApiError) as e:
            api.submit(changed, wait=False, idempotency_key="asset-42")
    assert (e.value.status, e.value.kind) == (422, "idempotency-key-reused")
    assert first["id"] in e.value.detail


def test_invalid_job_raises_with_every_field(server, tiny_job):
    job = copy.deepcopy(tiny_job)
    job["fine_mesh"]["materials"][0]["poisson_ratio"] = 0.7
    job["fine_mesh"]["tets"][3] = [0, 0, 1, 2]
    with client(server) as api, pytest.raises(ApiError) as e:
        api.submit(job)
    assert e.value.status == 422 and e.value.kind == "invalid-job"
    fields = [p.field for p in e.value.errors]
    assert any(f.startswith("fine_mesh.materials[0]") for f in fields), fields
    assert any(f.startswith("fine_mesh.tets[3]") for f in fields), fields


def test_malformed_job_is_a_400_naming_the_field(server, tiny_job):
    job = copy.deepcopy(tiny_job)
    job["method"]["colour"] = "red"
    with client(server) as api, pytest.raises(ApiError) as e:
        api.submit(job)
    assert e.value.status == 400 and e.value.kind == "malformed-job"
    assert e.value.errors and "colour" in e.value.errors[0].message


def test_wrong_token_is_refused(server, tiny_job):
    with Client(server.url, token="wrong") as api, pytest.raises(ApiError) as e:
        api.submit(tiny_job)
    assert (e.value.status, e.value.kind) == (401, "unauthorized")


def test_unknown_job_and_result_too_early(start_server, tiny_job):
    server = start_server("api")
    with client(server) as api:
        with pytest.raises(ApiError) as e:
            api.status("00000000-0000-4000-8000-000000000000")
        assert e.value.status == 404
        queued = api.submit(tiny_job, wait=False)
        with pytest.raises(ApiError) as e:
            api.result(queued["id"])
        assert e.value.status == 409


def test_cancel_ends_a_wait_with_job_failed(start_server, tiny_job):
    server = start_server("api")
    with client(server) as api:
        accepted = api.submit(tiny_job, wait=False)
        outcome: Dict[str, Any] = {}

        def wait() -> None:
            try:
                with client(server) as waiter:
                    outcome["final"] = waiter.wait(accepted["id"])
            except Exception as e:  # reported by the asserts below
                outcome["error"] = e

        waiter = threading.Thread(target=wait)
        waiter.start()
        cancelled = api.cancel(accepted["id"])
        waiter.join(30)
        assert cancelled["status"] == "cancelled"
        assert outcome.get("final", {}).get("status") == "cancelled", outcome
        with pytest.raises(ApiError) as e:
            api.cancel(accepted["id"])
        assert e.value.status == 409
        api.cancel(api.submit(tiny_job, idempotency_key="k1", wait=False)["id"])
        with pytest.raises(JobFailed) as failed:
            # the same key gives the cancelled job: the wait ends at once, with no result
            api.submit(tiny_job, idempotency_key="k1")
        assert failed.value.code == "cancelled"


@pytest.mark.parametrize("how", [signal.SIGTERM, signal.SIGKILL], ids=["sigterm", "sigkill"])
def test_wait_survives_a_server_restart(start_server, tiny_job, how):
    # an API-only node first: the job stays queued while the client follows it
    server = start_server("api")
    events: Events = []
    seen_stream = threading.Event()
    outcome: Dict[str, Any] = {}

    restarted_at: List[float] = []
    after_restart: Events = []

    def on_event(kind: str, data: Dict[str, Any]) -> None:
        events.append((kind, data))
        if restarted_at:
            after_restart.append((kind, data))
        if sum(k == "job" for k, _ in events) >= 2:  # the POST's answer, then the stream's first event
            seen_stream.set()

    def submit() -> None:
        try:
            with client(server, retry_for=60) as api:
                outcome["result"] = api.submit(tiny_job, on_event=on_event)
        except Exception as e:  # reported by the asserts below
            outcome["error"] = e

    thread = threading.Thread(target=submit)
    thread.start()
    assert seen_stream.wait(30), f"the client never followed the stream: {events}"
    server.stop(how)
    time.sleep(1.0)  # the client retries against a closed port meanwhile
    restarted_at.append(time.monotonic())
    server.start("all")  # same port, same database, now with a worker
    thread.join(60)
    assert not thread.is_alive(), "the wait did not end after the restart"
    assert "error" not in outcome, outcome.get("error")
    result = outcome["result"]
    assert len(result["elements"]) == len(result["coarse_mesh"]["tets"]) > 0
    statuses = [d["status"] for k, d in events if k == "job"]
    assert statuses[:2] == ["queued", "queued"] and statuses[-1] == "succeeded", statuses
    # the end came through a stream opened after the restart
    assert after_restart and after_restart[-1][1]["status"] == "succeeded", after_restart
    with client(server) as api:
        jobs = list(api.jobs())
    assert [j["status"] for j in jobs] == ["succeeded"], "one job, run once"


def test_unreachable_server_gives_up_after_retry_for():
    started = time.monotonic()
    with Client("http://127.0.0.1:9", retry_for=0.5) as api, pytest.raises(ServerUnreachable):
        api.status("00000000-0000-4000-8000-000000000000")
    assert time.monotonic() - started < 10
