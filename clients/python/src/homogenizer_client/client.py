"""The client of the homogenizer job service (openapi.yaml): submit a job,
follow it by its event stream, fetch its result, cancel it.

Every call that only reads (status, result, the event stream) and the
submission itself are retried with backoff while the server cannot be
reached or answers 5xx / 429, for up to ``retry_for`` seconds since the
first failure, so a server restart or a rolling update does not end a
wait. Retrying a submission is safe because each carries an
Idempotency-Key: the server answers a repeated key with the job it created.
"""

from __future__ import annotations

import json
import random
import time
import uuid
from typing import Any, Callable, Dict, Iterator, Mapping, Optional, Union

import httpx

from . import sse
from .errors import ApiError, HomogenizerError, JobFailed, ServerUnreachable

Json = Dict[str, Any]
#: Called with each event of a followed job: ("job", status) or ("progress", {stage, progress}).
EventCallback = Callable[[str, Json], None]

TERMINAL = frozenset({"succeeded", "failed", "cancelled"})


class _Transient(Exception):
    """An answer worth retrying (5xx, 429): carries the error and the server's Retry-After."""

    def __init__(self, error: ApiError) -> None:
        super().__init__(str(error))
        self.error = error


class _Backoff:
    """Exponential backoff with jitter (0.2 s doubling to ``cap``) while
    failures last less than ``retry_for`` seconds; a success resets it."""

    def __init__(self, retry_for: float, cap: float = 5.0, sleep: Callable[[float], None] = time.sleep) -> None:
        self.retry_for = retry_for
        self.cap = cap
        self.sleep = sleep
        self.reset()

    def reset(self) -> None:
        self.delay = 0.2
        self.failing_since: Optional[float] = None

    def failed(self, what: str, cause: BaseException, at_least: float = 0.0) -> None:
        """Sleeps before the next try, or raises ServerUnreachable when the
        failures have lasted ``retry_for``."""
        now = time.monotonic()
        if self.failing_since is None:
            self.failing_since = now
        elapsed = now - self.failing_since
        if elapsed >= self.retry_for:
            raise ServerUnreachable(what, elapsed, cause) from cause
        pause = max(at_least, self.delay * random.uniform(0.5, 1.0))
        self.sleep(min(pause, self.retry_for - elapsed))
        self.delay = min(self.delay * 2, self.cap)


def _object(value: Any, what: str) -> Json:
    """A JSON object of the server, or HomogenizerError (a proxy's answer, not the API's)."""
    if not isinstance(value, dict):
        raise HomogenizerError(f"{what}: expected a JSON object, got {type(value).__name__}")
    return value


def _check(response: httpx.Response) -> httpx.Response:
    """The response if it is a success; else raises its ApiError (wrapped in
    _Transient when it is worth retrying)."""
    if response.status_code < 400:
        return response
    error = ApiError.from_response(
        response.status_code,
        response.headers.get("content-type", ""),
        response.read(),
        response.headers.get("retry-after"),
    )
    if response.status_code >= 500 or response.status_code == 429:
        raise _Transient(error)
    raise error


class Client:
    """A connection to one server.

    >>> with Client("http://localhost:8080", token="...") as api:
    ...     result = api.submit(job)            # waits, returns the result JSON

    ``timeout`` bounds each request (connect, and silence on a read: the
    event stream sends a keep-alive every 15 s); ``retry_for`` bounds how
    long transient failures are retried.
    """

    def __init__(
        self,
        base_url: str,
        token: Optional[str] = None,
        *,
        timeout: float = 60.0,
        retry_for: float = 300.0,
        transport: Optional[httpx.BaseTransport] = None,
    ) -> None:
        headers = {"User-Agent": "homogenizer-client-python/0.1"}
        if token:
            headers["Authorization"] = f"Bearer {token}"
        self.retry_for = retry_for
        self._http = httpx.Client(base_url=base_url.rstrip("/"), headers=headers, timeout=timeout, transport=transport)

    def close(self) -> None:
        self._http.close()

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- plain calls ---------------------------------------------------------

    def _call(self, method: str, path: str, retry_for: Optional[float], **kwargs: Any) -> httpx.Response:
        backoff = _Backoff(self.retry_for if retry_for is None else retry_for)
        while True:
            try:
                return _check(self._http.request(method, path, **kwargs))
            except httpx.TransportError as e:
                backoff.failed(f"{method} {path}", e)
            except _Transient as t:
                backoff.failed(f"{method} {path}", t.error, at_least=t.error.retry_after or 0.0)

    def status(self, job_id: str, *, retry_for: Optional[float] = None) -> Json:
        """The job's status (GET /v1/jobs/{id}): status, stage, progress, attempts, error, timings..."""
        return _object(self._call("GET", f"/v1/jobs/{job_id}", retry_for).json(), "GET /v1/jobs/{id}")

    def result(self, job_id: str, *, retry_for: Optional[float] = None) -> Json:
        """The result JSON of a succeeded job (the CLI's result, byte for byte);
        ApiError 409 while the job has not succeeded."""
        return _object(self._call("GET", f"/v1/jobs/{job_id}/result", retry_for).json(), "GET /v1/jobs/{id}/result")

    def cancel(self, job_id: str) -> Json:
        """Cancels a queued job (then ``cancelled``) or asks a running one to
        stop (``cancel_requested``; it ends ``cancelled`` shortly). ApiError
        409 for a finished job. Not retried: a DELETE that reached the server
        but whose answer was lost would give 409 the second time."""
        return _object(self._call("DELETE", f"/v1/jobs/{job_id}", 0.0).json(), "DELETE /v1/jobs/{id}")

    def jobs(self, status: Optional[str] = None, *, page_size: int = 20) -> Iterator[Json]:
        """Every job (newest first), optionally of one status, page by page."""
        cursor: Optional[str] = None
        while True:
            params: Dict[str, Union[str, int]] = {"limit": page_size}
            if status:
                params["status"] = status
            if cursor:
                params["cursor"] = cursor
            page = _object(self._call("GET", "/v1/jobs", None, params=params).json(), "GET /v1/jobs")
            yield from page["jobs"]
            cursor = page.get("next_cursor")
            if not cursor:
                return

    # -- submit and wait -----------------------------------------------------

    def submit(
        self,
        job: Union[Mapping[str, Any], str, bytes],
        wait: bool = True,
        *,
        idempotency_key: Optional[str] = None,
        on_event: Optional[EventCallback] = None,
    ) -> Json:
        """Submits a job (a dict, or its JSON text).

        ``wait=False``: returns the job's status as the server accepted it
        (``status["id"]`` names it). ``wait=True``: follows the job until it
        has finished and returns its result; raises JobFailed if it failed
        or was cancelled, ApiError if it was refused (``errors`` lists every
        problem of an invalid job).

        ``idempotency_key``: the same key with the same body gives the same
        job (a pipeline re-running a step does not queue it twice); by
        default a fresh key per call, so that the client's own retries of
        this POST never queue a job twice.
        """
        body = job if isinstance(job, (str, bytes)) else json.dumps(job)
        key = idempotency_key or f"py-{uuid.uuid4()}"
        status = _object(
            self._call(
                "POST",
                "/v1/jobs",
                None,
                content=body,
                headers={"Content-Type": "application/json", "Idempotency-Key": key},
            ).json(),
            "POST /v1/jobs",
        )
        if not wait:
            return status
        if on_event is not None:
            on_event("job", status)
        final = self.wait(status["id"], on_event=on_event)
        if final["status"] != "succeeded":
            raise JobFailed(final)
        return self.result(final["id"])

    def wait(self, job_id: str, *, on_event: Optional[EventCallback] = None, retry_for: Optional[float] = None) -> Json:
        """Follows the job's event stream (GET /v1/jobs/{id}/events) until it
        has finished; returns its last status (succeeded, failed or
        cancelled: no exception for the latter two).

        A dropped stream (a server restart, a proxy's timeout, a stream that
        ends before the job did) is opened again with backoff; each new
        stream begins with the job's whole status, so nothing is lost
        between two streams."""
        backoff = _Backoff(self.retry_for if retry_for is None else retry_for)
        what = f"GET /v1/jobs/{job_id}/events"
        while True:
            try:
                with self._http.stream("GET", f"/v1/jobs/{job_id}/events", headers={"Accept": "text/event-stream"}) as r:
                    _check(r)
                    for event in sse.parse(r.iter_lines()):
                        backoff.reset()
                        if event.event not in ("job", "progress"):
                            continue
                        data = _object(json.loads(event.data), f"{what}: event {event.event}")
                        if on_event is not None:
                            on_event(event.event, data)
                        if event.event == "job" and data.get("status") in TERMINAL:
                            return data
                # the stream ended before the job did: the server is shutting down
                backoff.failed(what, ConnectionError("the event stream ended before the job finished"))
            except httpx.TransportError as e:
                backoff.failed(what, e)
            except _Transient as t:
                backoff.failed(what, t.error, at_least=t.error.retry_after or 0.0)
