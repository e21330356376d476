"""What the command-line tests share: running ``faultbed`` in-process, and a fault
that drains the battery over a window (for missions whose faults a test places)."""

from __future__ import annotations

import signal
from typing import Any

from faultbed.detector.cli import main


def sigint_at_default() -> None:
    """``preexec_fn`` for a child that a test sends SIGINT: a background job of a
    non-interactive shell starts its children with SIGINT ignored, and faultbed (as
    Unix programs do) keeps an inherited "ignore", so the test must not assume it."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def run_cli(capsys: Any, *args: str) -> tuple[int, str, str]:
    """Run the CLI entry point on ``args``; returns (exit code, stdout, stderr)."""
    try:
        main(list(args))
        code = 0
    except SystemExit as exc:
        code = exc.code or 0
    out = capsys.readouterr()
    return code, out.out, out.err


class DrainWindow:
    """A fault active on [start, end) that drains the battery."""

    kind = "power_drain"

    def __init__(self, name: str, start: float, end: float):
        self.name, self.start, self.end = name, start, end

    def intensity(self, t: float) -> float:
        return 1.0 if self.start <= t < self.end else 0.0

    def apply(self, effects: Any, level: float) -> None:
        effects.parasitic_conductance = 0.3

    def window(self) -> dict[str, Any]:
        return {"name": self.name, "kind": self.kind, "start": self.start, "end": self.end}
