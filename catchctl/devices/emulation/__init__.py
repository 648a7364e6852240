"""The virtual rig: emulated Paxini board and Realman controller driven by the plant.

- :mod:`~catchctl.devices.emulation.paxini_board`: the boards' serial protocol on a pty;
- :mod:`~catchctl.devices.emulation.arm_controller`: a Realman controller on loopback TCP
  (newline-terminated JSON commands, after the controller's documented JSON protocol);
- :mod:`~catchctl.devices.emulation.realman_link`: the stand-in for the SDK's
  ``RoboticArm`` that talks to it (named by the station file's ``[arm] sdk_module``);
- :mod:`~catchctl.devices.emulation.faults`: the fault model, read from TOML;
- :mod:`~catchctl.devices.emulation.rig`: the plant, both endpoints and the station file.

Everything listens on this machine only (a pty, 127.0.0.1).
"""

__all__: list[str] = []
