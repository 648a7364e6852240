"""A stand-in for Realman's ``Robotic_Arm.rm_robot_interface`` that talks to the virtual rig.

Named by a station file's ``[arm] sdk_module = "catchctl.devices.emulation.realman_link"``
(the virtual rig writes it); :class:`~catchctl.devices.realman.RealmanArm` imports it in
place of the SDK and calls it exactly as it calls the SDK. It offers only what the driver
uses (``RoboticArm``, ``rm_thread_mode_e`` and the ``rm_*`` methods listed in
:mod:`catchctl.devices.realman`), with the SDK's signatures and return conventions, and
sends each call as one newline-terminated JSON command to
:class:`~catchctl.devices.emulation.arm_controller.ArmControllerEmulator`.

Why a stand-in and not the SDK itself: the SDK's Python layer wraps a closed native
library whose connection sequence and reply formats are not documented, and the
emulated controller implements only a simplified form of the controller's JSON protocol.

Return codes are the SDK's: 0 success, 1 rejected, -1 send failed, -2 no reply,
-3 unparsable reply.
"""

from __future__ import annotations

import enum
import json
import socket
import threading
from dataclasses import dataclass
from typing import Any

__all__ = ["RoboticArm", "rm_thread_mode_e"]

_REPLY_TIMEOUT_S = 1.0


class rm_thread_mode_e(enum.IntEnum):  # the SDK's name
    """The SDK's thread modes (the stand-in has one connection whatever the mode)."""

    RM_SINGLE_MODE_E = 0
    RM_DUAL_MODE_E = 1
    RM_TRIPLE_MODE_E = 2


@dataclass
class _Handle:
    id: int


class RoboticArm:
    """The SDK's ``RoboticArm`` over the emulated controller's socket."""

    def __init__(self, mode: rm_thread_mode_e | None = None) -> None:
        self.mode = mode
        self.arm_dof = 6
        self._sock: socket.socket | None = None
        self._reader: Any = None
        self._lock = threading.Lock()

    def rm_create_robot_arm(
        self, ip: str, port: int, level: int = 3, log_func: Any = None
    ) -> _Handle:
        """Connect; the handle's ``id`` is -1 when the controller is unreachable."""
        try:
            self._sock = socket.create_connection((ip, int(port)), timeout=_REPLY_TIMEOUT_S)
        except OSError:
            return _Handle(id=-1)
        # a pass-through pose and the state request after it are two small writes: with
        # Nagle's algorithm the second waits for the controller's delayed ACK (40 ms)
        self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._reader = self._sock.makefile("rb")
        return _Handle(id=1)

    def rm_delete_robot_arm(self) -> int:
        """Close the connection."""
        sock, self._sock = self._sock, None
        if sock is not None:
            self._reader.close()
            sock.close()
        return 0

    def _send(self, command: str, **fields: Any) -> int:
        if self._sock is None:
            return -1
        try:
            self._sock.sendall(json.dumps({"command": command, **fields}).encode() + b"\r\n")
        except OSError:
            return -1
        return 0

    def _call(self, command: str, **fields: Any) -> tuple[int, dict[str, Any]]:
        with self._lock:
            code = self._send(command, **fields)
            if code != 0:
                return code, {}
            try:
                line = self._reader.readline()
            except OSError:
                return -2, {}
        if not line:
            return -2, {}
        try:
            reply = json.loads(line)
            return int(reply["code"]), reply
        except (ValueError, KeyError, TypeError):
            return -3, {}

    def rm_change_tool_frame(self, tool_name: str) -> int:
        """Select a tool frame by name."""
        return self._call("change_tool_frame", tool_name=tool_name)[0]

    def rm_get_current_tool_frame(self) -> tuple[int, dict[str, Any]]:
        """The selected tool frame (name, pose)."""
        code, reply = self._call("get_current_tool_frame")
        return code, reply.get("frame", {})

    def rm_get_current_arm_state(self) -> tuple[int, dict[str, Any]]:
        """Pose (m, rad), joints (deg) and error codes."""
        code, reply = self._call("get_current_arm_state")
        return code, reply.get("arm_state", {})

    def rm_movel(self, pose: list[float], v: int, r: int, connect: int, block: int) -> int:
        """Planned straight-line move (the emulated arm arrives at once)."""
        return self._call("movel", pose=list(pose), v=v, r=r, trajectory_connect=connect)[0]

    def rm_movep_canfd(
        self, pose: list[float], follow: bool, trajectory_mode: int = 0, radio: int = 0
    ) -> int:
        """Pose pass-through: sent without a reply, as on the real controller."""
        with self._lock:
            return self._send("movep_canfd", pose=list(pose), follow=bool(follow))

    def rm_set_arm_slow_stop(self) -> int:
        """Stop on the trajectory."""
        return self._call("set_arm_slow_stop")[0]

    def rm_set_arm_stop(self) -> int:
        """Stop at once."""
        return self._call("set_arm_stop")[0]
