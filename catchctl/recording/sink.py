"""What a recorder hands every message it writes to, besides its log: a :class:`MessageSink`.

:class:`~catchctl.recording.writer.RunRecorder` calls ``sink.publish`` once for each
message it adds to the MCAP file, with the bytes it wrote, so a sink sees the log's
topics, schemas and messages exactly (:class:`catchctl.recording.live.LiveServer`
publishes them on a Foxglove WebSocket server). ``publish`` runs inside the control loop:
it must return at once, whatever its consumers do.
"""

from __future__ import annotations

from typing import Protocol

__all__ = ["MessageSink"]


class MessageSink(Protocol):
    """Receives every message a recorder writes, as written."""

    def publish(
        self, topic: str, schema_name: str, schema_text: str, log_time_ns: int, data: bytes
    ) -> None:
        """One message: its topic, ``ros2msg`` schema (name and concatenated text), log
        time (ns since the Unix epoch) and CDR bytes. Must not block."""
        ...
