"""A Foxglove WebSocket protocol client for the live tests, written from the protocol's spec.

It speaks the protocol on its own (the ``websockets`` package for the transport, JSON
control messages, the binary ``Message Data`` frame: opcode 1, uint32 subscription id,
uint64 log time, payload), so the tests check the server against the protocol, not
against the SDK's own client. It runs on a thread, connects as soon as the server
listens, subscribes to every channel the server advertises, and keeps each message it
receives as ``(topic, log_time_ns, bytes)``. A *stalled* client subscribes and then
never reads again, as a Foxglove app whose tab froze would.
"""

from __future__ import annotations

import json
import struct
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

__all__ = ["LiveClient", "Received"]

SUBPROTOCOL = "foxglove.sdk.v1"
_MESSAGE_DATA = 0x01
_HEADER = struct.Struct("<BIQ")


@dataclass
class Received:
    """What a client saw: the channels advertised (by id) and the messages, in order."""

    channels: dict[int, dict[str, Any]] = field(default_factory=dict)
    messages: list[tuple[str, int, bytes]] = field(default_factory=list)
    server_info: dict[str, Any] | None = None


class LiveClient:
    """Connect to ``ws://127.0.0.1:port`` on a thread; :meth:`close` stops it and joins."""

    def __init__(self, port: int, *, stall: bool = False, timeout_s: float = 60.0) -> None:
        self.port, self.stall = port, stall
        self.received = Received()
        self.connected = threading.Event()
        self.subscribed = threading.Event()
        self._stop = threading.Event()
        self._deadline = time.monotonic() + timeout_s
        self._subs: dict[int, int] = {}  # subscription id -> channel id
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="live-test-client", daemon=True)
        self._thread.start()

    def _connect(self) -> Any:
        while not self._stop.is_set() and time.monotonic() < self._deadline:
            try:
                # max_queue=1: a stalled client stops reading its socket after one frame,
                # so the server's sends back up as they would for a frozen app
                return connect(
                    f"ws://127.0.0.1:{self.port}",
                    subprotocols=[SUBPROTOCOL],
                    max_size=None,
                    max_queue=1 if self.stall else 16,
                    open_timeout=5,
                    close_timeout=0.5,
                )
            except OSError:
                time.sleep(0.005)
        return None

    def _run(self) -> None:
        try:
            ws = self._connect()
            if ws is None:
                return
            with ws:
                self.connected.set()
                self._loop(ws)
        except BaseException as exc:  # reported to the test by close()
            self.error = exc

    def _loop(self, ws: Any) -> None:
        while not self._stop.is_set():
            if self.stall and self.subscribed.is_set():
                self._stop.wait(0.05)
                continue
            try:
                msg = ws.recv(timeout=0.05)
            except TimeoutError:
                continue
            except ConnectionClosed:
                return
            if isinstance(msg, str):
                self._control(ws, json.loads(msg))
            elif msg[0] == _MESSAGE_DATA:
                _, sub_id, log_time = _HEADER.unpack_from(msg)
                topic = self.received.channels[self._subs[sub_id]]["topic"]
                self.received.messages.append((topic, log_time, bytes(msg[_HEADER.size :])))

    def _control(self, ws: Any, msg: dict[str, Any]) -> None:
        op = msg.get("op")
        if op == "serverInfo":
            self.received.server_info = msg
        elif op == "advertise":
            subs = []
            for ch in msg["channels"]:
                self.received.channels[ch["id"]] = ch
                sub_id = len(self._subs) + 1
                self._subs[sub_id] = ch["id"]
                subs.append({"id": sub_id, "channelId": ch["id"]})
            ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            self.subscribed.set()

    def close(self) -> Received:
        """Stop, join the thread (raising what it raised) and return what it received."""
        self._stop.set()
        self._thread.join(timeout=30)
        assert not self._thread.is_alive(), "live test client did not stop"
        if self.error is not None:
            raise self.error
        return self.received


def main(argv: list[str] | None = None) -> None:
    """``python tests/live_client.py PORT [--stall]``: a client in a process of its own.

    Runs until its standard input closes, then prints how many messages it received (the
    benchmark's client: in the measured process, its Python work would take the loop's
    interpreter lock, which a Foxglove app in its own process never does).
    """
    import argparse
    import sys

    ap = argparse.ArgumentParser()
    ap.add_argument("port", type=int)
    ap.add_argument("--stall", action="store_true")
    args = ap.parse_args(argv)
    client = LiveClient(args.port, stall=args.stall)
    sys.stdin.read()
    print(len(client.close().messages), flush=True)


if __name__ == "__main__":
    main()
