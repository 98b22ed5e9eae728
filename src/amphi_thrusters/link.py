"""The serial link to the motor controller: pyserial, frames of ``amphi_thrusters.protocol`` numbered in order."""

from __future__ import annotations

import contextlib
import termios
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from amphi_thrusters import protocol

DEFAULT_BAUD = 115200  # a 4-jet THRUST frame is 17 bytes: 50 Hz uses 7 % of the line


class LinkError(Exception):
    """The serial port cannot be opened or written (one line for the user)."""


class SerialLink:
    """Writes frames to ``port`` (e.g. ``/dev/ttyTHS1`` on a Jetson's UART, a pseudo-terminal in tests)."""

    def __init__(self, port: str, baudrate: int = DEFAULT_BAUD, write_timeout_s: float = 0.05) -> None:
        import serial  # pyserial

        try:
            self._serial: Any = serial.Serial(port, baudrate=baudrate, timeout=0, write_timeout=write_timeout_s)
        except (serial.SerialException, ValueError, OSError) as exc:
            raise LinkError(f"--port {port}: cannot open the serial port ({exc})") from None
        # termios.error (not an OSError): pyserial's flush drains the line with tcdrain, which fails once the port
        # is gone (a USB adapter pulled, the controller end of a pty closed)
        self._errors: tuple[type[BaseException], ...] = (serial.SerialException, OSError, termios.error)
        self.port = port
        self.seq = 0  # the sequence number of the next frame
        self.frames = 0
        self.bytes = 0
        self.write_errors = 0

    def send(self, kind: int, payload: bytes = b"") -> bytes:
        """Encode and write one frame; returns it. A failed write is counted (the next frame still follows)."""
        frame = protocol.encode(kind, self.seq, payload)
        self.seq = (self.seq + 1) & 0xFFFF
        try:
            self._serial.write(frame)
        except self._errors:
            self.write_errors += 1
            return frame
        self.frames += 1
        self.bytes += len(frame)
        return frame

    def thrust(self, thrust_n: Sequence[float] | NDArray[np.float64], flags: int) -> bytes:
        return self.send(protocol.THRUST, protocol.thrust_payload(thrust_n, flags))

    def close(self) -> None:
        """Flush what is written and close; a port that is already gone is closed without an error."""
        with contextlib.suppress(*self._errors):
            self._serial.flush()
        with contextlib.suppress(*self._errors):
            self._serial.close()
