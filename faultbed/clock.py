"""The sample clock every layer shares: faultbed records, learns and detects at 50 Hz.

One definition, imported by the simulator (its step), the scenario schema (fault times
on the sample grid), recordings (their time base), the Teachers (finite differences)
and the detector (delays and durations in steps). This module imports nothing.

Examples
--------
>>> SAMPLE_RATE_HZ * SAMPLE_PERIOD_S
1.0
>>> seconds_to_steps(2.0)
100
"""

from __future__ import annotations

SAMPLE_RATE_HZ: float = 50.0
"""Samples per second of every recording and of the online detector."""

SAMPLE_PERIOD_S: float = 0.02
"""Seconds between two samples (``1 / SAMPLE_RATE_HZ``, written out so it is exact)."""

SAMPLES_PER_S: int = 50
""":data:`SAMPLE_RATE_HZ` as an integer, for step counts."""


def seconds_to_steps(seconds: float) -> int:
    """The nearest whole number of samples in ``seconds``."""
    return round(seconds * SAMPLE_RATE_HZ)
