"""The exceptions of the client: an error answer of the server (problem+json),
a job that ended without a result, and a wait that gave up."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, List, Mapping, Optional


@dataclass(frozen=True)
class FieldProblem:
    """One problem of an invalid job: the JSON path of the field and what is wrong."""

    field: str
    message: str

    def __str__(self) -> str:
        return f"{self.field}: {self.message}"


class HomogenizerError(Exception):
    """Base class of every error this client raises."""


@dataclass
class ApiError(HomogenizerError):
    """An error answer of the server (RFC 9457 application/problem+json).

    ``kind`` is the slug of the problem type (``invalid-job``, ``not-found``,
    ``queue-full``, ...); ``errors`` lists every problem of an invalid job.
    """

    status: int
    kind: str
    title: str
    detail: str
    errors: List[FieldProblem] = field(default_factory=list)
    retry_after: Optional[float] = None

    def __post_init__(self) -> None:
        super().__init__(str(self))

    def __str__(self) -> str:
        return f"{self.status} {self.title}: {self.detail}"

    @classmethod
    def from_response(cls, status: int, content_type: str, body: bytes, retry_after: Optional[str]) -> "ApiError":
        """The error of an answer; a body that is not problem+json (a proxy's
        error page) keeps its first characters as the detail."""
        problem: Mapping[str, Any] = {}
        if "json" in content_type:
            try:
                import json

                loaded = json.loads(body)
                if isinstance(loaded, dict):
                    problem = loaded
            except ValueError:
                pass
        kind = str(problem.get("type", "")).rsplit("/", 1)[-1] or "http-error"
        errors = [
            FieldProblem(str(e.get("field", "")), str(e.get("message", "")))
            for e in problem.get("errors", []) or []
            if isinstance(e, dict)
        ]
        detail = problem.get("detail")
        if detail is None:
            detail = body[:200].decode("utf-8", "replace")
        after: Optional[float] = None
        if retry_after is not None:
            try:
                after = float(retry_after)
            except ValueError:
                after = None
        return cls(
            status=status,
            kind=kind,
            title=str(problem.get("title", "HTTP error")),
            detail=str(detail),
            errors=errors,
            retry_after=after,
        )


class JobFailed(HomogenizerError):
    """A job that ended ``failed`` or ``cancelled``: ``job`` is its last status,
    ``code`` and ``message`` its error (``cancelled`` for a cancelled job)."""

    def __init__(self, job: Mapping[str, Any]) -> None:
        error = job.get("error") or {}
        self.job = dict(job)
        self.status: str = str(job.get("status"))
        self.code: str = str(error.get("code", self.status))
        self.message: str = str(error.get("message", ""))
        super().__init__(f"job {job.get('id')} {self.status}: {self.code}: {self.message}")


class ServerUnreachable(HomogenizerError):
    """The server could not be reached (or kept answering 5xx) for longer than
    ``retry_for`` seconds; ``cause`` is the last failure."""

    def __init__(self, what: str, seconds: float, cause: BaseException) -> None:
        self.cause = cause
        super().__init__(f"{what}: no answer for {seconds:.1f} s; last error: {cause}")
