"""A parser of the server-sent events wire format (WHATWG HTML, "event
stream interpretation"): the server's `event: job` / `event: progress`
frames, its keep-alive comments ignored."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Iterator, List, Optional


@dataclass(frozen=True)
class Event:
    event: str
    data: str
    id: Optional[str] = None


def parse(lines: Iterable[str]) -> Iterator[Event]:
    """Events of a stream of lines (without their line endings). A frame ends
    at a blank line; a frame cut off by the end of the stream is dropped, as
    the standard says."""
    name = ""
    data: List[str] = []
    last_id: Optional[str] = None
    for raw in lines:
        line = raw.rstrip("\r\n")
        if not line:
            if data:
                yield Event(event=name or "message", data="\n".join(data), id=last_id)
            name, data = "", []
            continue
        if line.startswith(":"):
            continue  # a comment: the server's keep-alive
        key, _, value = line.partition(":")
        if value.startswith(" "):
            value = value[1:]
        if key == "event":
            name = value
        elif key == "data":
            data.append(value)
        elif key == "id":
            last_id = value
        # `retry` and unknown fields: ignored (the client has its own backoff)
