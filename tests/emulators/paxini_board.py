"""The Paxini board emulators, now package code (:mod:`catchctl.devices.emulation.paxini_board`)."""

from catchctl.devices.emulation.paxini_board import HighSpeedBoardEmulator, SerialConverterEmulator

__all__ = ["HighSpeedBoardEmulator", "SerialConverterEmulator"]
