"""What a run shows on stderr while it runs: the sim's progress and the orchestrator's messages."""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import IO

PROGRESS_EVERY_S = 5.0  # progress line period when stderr is not a terminal


class Progress:
    """Live progress on stderr: rewritten in place on a terminal, a line every PROGRESS_EVERY_S otherwise."""

    def __init__(self, stream: IO[str], duration_s: float) -> None:
        self.stream = stream
        self.duration_s = duration_s
        self.tty = bool(getattr(stream, "isatty", lambda: False)())
        self._last = 0.0
        self._pending_newline = False

    @staticmethod
    def line(values: Mapping[str, str], duration_s: float) -> str:
        """``sim t = 12.300 / 40 s ( 30.8%)  8.4x real time  events 57`` from the sim's diagnostics values."""
        try:
            k, n = int(values.get("sample", "0")), int(values.get("samples", "0"))
        except ValueError:
            k, n = 0, 0
        pct = f" ({100 * k / n:5.1f}%)" if n else ""
        rtf = values.get("sim_per_wall", "none")
        try:
            rtf_s = f"{float(rtf):.1f}x real time"
        except ValueError:
            rtf_s = "real-time factor -"
        text = (f"sim t = {values.get('sim_time_s', '?')} / {duration_s:g} s{pct}  {rtf_s}  "
                f"events {values.get('events', '?')}")
        held = values.get("held_commands", "0")
        if held not in ("0", ""):
            text += f"  held commands {held}"
        return text

    @staticmethod
    def final_values(samples: int, dt: float, events: int, sim_per_wall: object) -> dict[str, str]:
        """The values of the last progress line, from a finished run's summary (samples, dt in s, events, sim s per
        wall s): the sim's own last status may not have come in before it exited."""
        return {"sample": str(samples), "samples": str(samples), "sim_time_s": f"{samples * dt:.3f}",
                "sim_per_wall": "none" if sim_per_wall is None else str(sim_per_wall), "events": str(events)}

    def update(self, values: Mapping[str, str], force: bool = False) -> None:
        now = time.monotonic()
        if not self.tty and not force and now - self._last < PROGRESS_EVERY_S:
            return
        self._last = now
        text = self.line(values, self.duration_s)
        if self.tty:
            self.stream.write(f"\r\x1b[K{text}")
            self._pending_newline = True
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def message(self, text: str) -> None:
        self.finish_line()
        self.stream.write(text + "\n")
        self.stream.flush()

    def finish_line(self) -> None:
        if self._pending_newline:
            self.stream.write("\n")
            self.stream.flush()
            self._pending_newline = False


def say(stream: IO[str], text: str) -> None:
    """One line on ``stream``, at once."""
    stream.write(text + "\n")
    stream.flush()
