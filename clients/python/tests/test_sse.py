"""The event-stream parser on the wire format's corner cases."""

from homogenizer_client import sse


def test_frames_comments_and_multiline_data():
    lines = [
        ": keep-alive",
        "event: job",
        'data: {"status":',
        'data: "queued"}',
        "",
        "",
        "event:progress\r",
        "data:{}",
        "id: 7",
        "",
        "data: cut off by the end of the stream",
    ]
    events = list(sse.parse(lines))
    assert events == [
        sse.Event("job", '{"status":\n"queued"}'),
        sse.Event("progress", "{}", id="7"),
    ]


def test_unnamed_event_is_a_message():
    assert list(sse.parse(["data: x", ""])) == [sse.Event("message", "x")]
