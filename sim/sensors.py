"""Generic sensor faults on the recorded channels, consistent with the derived ones.

A :class:`SensorEffect` (written into :attr:`Effects.sensor <sim.effects.Effects>` by
the ``sensor`` fault kind) changes what channels *read*, not what the robot does: the
speed controller and the waypoint follower still see the true values. Modes, at the
fault's level ``a`` in (0, 1]:

=========  =====================================================================
mode       reading
=========  =====================================================================
bias       ``x + a * offset``
gain       ``x * (1 + a * (gain - 1))``
noise      ``x + a * sigma * z``, ``z`` standard normal, one draw per channel a sample
stuck      the value of the sample before the fault began
dropout    NaN
delay      the value ``delay_s`` earlier (the lag builds up from the onset: until
           ``delay_s`` has passed the channel reads its value at onset)
quantise   ``step * round(x / step)``
spike      ``x +- a * amplitude`` on a sample with probability ``rate_hz / 50``
=========  =====================================================================

Derived channels follow their sources (:func:`apply_sensors`): a fault on a wheel's
speed moves ``odom.v`` and ``odom.w``, computed from the encoders, and one on
``battery.voltage`` or ``battery.current`` moves ``battery.power``; a fault on a
derived channel itself moves nothing upstream. The random draws come from a generator
per fault and mission (the mission's own seed and the fault's name), so the same
scenario and seed give the same bytes, and a twin is untouched.
"""

from __future__ import annotations

import math
import zlib
from collections import deque
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from faultbed.sim.channels import CHANNEL_INDEX

__all__ = ["DERIVED", "MODES", "SensorEffect", "SensorState", "apply_sensors"]

MODES = ("bias", "gain", "noise", "stuck", "dropout", "delay", "quantise", "spike")
_W = ("fl", "fr", "rl", "rr")
_SPEED = [CHANNEL_INDEX[f"wheel.{w}.speed"] for w in _W]
_BV, _BI, _BP = (CHANNEL_INDEX[f"battery.{n}"] for n in ("voltage", "current", "power"))
_OV, _OW = CHANNEL_INDEX["odom.v"], CHANNEL_INDEX["odom.w"]
#: Derived channel -> the channels it is computed from.
DERIVED: dict[str, tuple[str, ...]] = {
    "odom.v": tuple(f"wheel.{w}.speed" for w in _W),
    "odom.w": tuple(f"wheel.{w}.speed" for w in _W),
    "battery.power": ("battery.voltage", "battery.current"),
}
_DERIVED_IDX = {CHANNEL_INDEX[k] for k in DERIVED}


@dataclass(frozen=True)
class SensorEffect:
    """One active sensor fault at one sample: which channels, how, and how much."""

    name: str
    channels: tuple[int, ...]
    mode: str
    level: float
    offset: float = 0.0
    gain: float = 1.0
    sigma: float = 0.0
    delay_samples: int = 0
    step: float = 0.0
    rate_hz: float = 0.0
    amplitude: float = 0.0


class SensorState:
    """What the sensor faults of one run remember between samples."""

    def __init__(self, seed_seq: np.random.SeedSequence | None) -> None:
        self._seed = seed_seq
        self._rng: dict[str, np.random.Generator] = {}
        self._held: dict[str, list[float]] = {}
        self._history: dict[str, deque] = {}
        #: the true row of the sample before this one (the simulator sets it each step)
        self.previous: list[float] | None = None

    def rng(self, name: str) -> np.random.Generator:
        """The generator of the fault ``name`` in this run."""
        g = self._rng.get(name)
        if g is None:
            base = [] if self._seed is None else [self._seed.entropy or 0, *self._seed.spawn_key]
            g = np.random.default_rng([*base, zlib.crc32(name.encode())])
            self._rng[name] = g
        return g

    def forget_inactive(self, active: set[str]) -> None:
        """A fault that stopped acting starts afresh if it acts again (stuck, delay)."""
        for store in (self._held, self._history):
            for k in [k for k in store if k not in active]:
                del store[k]


def _one(e: SensorEffect, row: list[float], true: list[float], state: SensorState) -> None:
    m = e.mode
    if m == "bias":
        for i in e.channels:
            row[i] += e.level * e.offset
    elif m == "gain":
        f = 1.0 + e.level * (e.gain - 1.0)
        for i in e.channels:
            row[i] *= f
    elif m == "noise":
        z = state.rng(e.name).standard_normal(len(e.channels))
        for i, zi in zip(e.channels, z.tolist(), strict=True):
            row[i] += e.level * e.sigma * zi
    elif m == "stuck":
        held = state._held.get(e.name)
        if held is None:
            prev = state.previous if state.previous is not None else true
            held = state._held[e.name] = [prev[i] for i in e.channels]
        for i, v in zip(e.channels, held, strict=True):
            row[i] = v
    elif m == "dropout":
        for i in e.channels:
            row[i] = math.nan
    elif m == "delay":
        hist = state._history.get(e.name)
        if hist is None:
            hist = state._history[e.name] = deque(maxlen=e.delay_samples + 1)
        hist.append([row[i] for i in e.channels])
        old = hist[0]
        for i, v in zip(e.channels, old, strict=True):
            row[i] = v
    elif m == "quantise":
        for i in e.channels:
            if math.isfinite(row[i]):
                row[i] = e.step * round(row[i] / e.step)
    elif m == "spike":
        g = state.rng(e.name)
        hit = g.random(len(e.channels)) < e.rate_hz * 0.02
        sign = g.random(len(e.channels)) < 0.5
        for i, h, s in zip(e.channels, hit.tolist(), sign.tolist(), strict=True):
            if h:
                row[i] += (1.0 if s else -1.0) * e.level * e.amplitude
    else:  # pragma: no cover - the fault kind checks the mode
        raise ValueError(f"sensor: unknown mode {m!r}")


def apply_sensors(
    row: list[float], effects: list[SensorEffect], state: SensorState, geometry: Any
) -> list[float]:
    """The row as read under ``effects`` (in place), derived channels recomputed.

    Faults on source channels act first; the derived channels of any source they
    touched are then recomputed from the read values (with the simulator's own
    formulas and ``geometry``); faults on derived channels act last.
    """
    true = list(row)
    state.forget_inactive({e.name for e in effects} | {e.name + "#d" for e in effects})
    touched: set[int] = set()
    for e in effects:
        src = tuple(i for i in e.channels if i not in _DERIVED_IDX)
        if src:
            _one(replace(e, channels=src), row, true, state)
            touched.update(src)
    if touched & set(_SPEED):
        r0, track = geometry.wheel_radius, geometry.track_eff
        left = 0.5 * (row[_SPEED[0]] + row[_SPEED[2]])
        right = 0.5 * (row[_SPEED[1]] + row[_SPEED[3]])
        row[_OV] = r0 * 0.5 * (left + right)
        row[_OW] = r0 * (right - left) / track
    if touched & {_BV, _BI}:
        row[_BP] = row[_BV] * row[_BI]
    for e in effects:
        der = tuple(i for i in e.channels if i in _DERIVED_IDX)
        if der:
            _one(replace(e, channels=der, name=e.name + "#d"), row, true, state)
    return row
