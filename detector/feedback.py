"""Feedback strategies: when does the online detector want to ask the operator?

Three strategies, the paper's comparison (DESIGN.md section 3, steps 6-7):

- ``none``: the static Student, it never asks, the head never changes;
- ``uncertainty``: ask when the uncertainty ``sigma^2 x^T P x`` is at least ``tau``
  (the paper's method; ``tau = 0`` asks at every step);
- ``random``: ask with probability ``p`` at each step (1% in the paper), seeded.

A strategy is consulted once per *scored* step (a step with features, that is after
the L-sample warm-up), and only says whether it *wants* to ask; the detector asks
only if the operator also accepts (see :mod:`detector.operators`). The random
strategy draws exactly one uniform number per scored step, whether or not the
operator accepts, so its draws do not depend on the operator or on the head.

Examples
--------
>>> s = make_strategy("uncertainty", tau=0.5)
>>> [s.wants(u) for u in (0.1, 0.5, float("nan"))]
[False, True, False]
>>> r1, r2 = make_strategy("random", p=0.3, seed=4), make_strategy("random", p=0.3, seed=4)
>>> [r1.wants(0.0) for _ in range(8)] == [r2.wants(0.0) for _ in range(8)]
True
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = [
    "STRATEGIES",
    "NoFeedback",
    "RandomFeedback",
    "Strategy",
    "UncertaintyFeedback",
    "make_strategy",
]

STRATEGIES = ("none", "uncertainty", "random")


class Strategy:
    """Base class: ``wants`` for one step, ``wants_block`` for a replay block."""

    name = "strategy"
    #: whether decisions read the uncertainty (a replay may skip computing it otherwise)
    needs_uncertainty = False

    def wants(self, uncertainty: float) -> bool:
        """Whether to ask at this scored step (consumes this step's random draw)."""
        raise NotImplementedError

    def wants_block(self, uncertainty: np.ndarray) -> np.ndarray:
        """Decisions for the next ``len(uncertainty)`` scored steps, consuming nothing.

        Call :meth:`advance` with the number of steps actually used.
        """
        raise NotImplementedError

    def advance(self, n: int) -> None:
        """Consume the draws of ``n`` scored steps (after :meth:`wants_block`)."""

    def get_state(self) -> dict[str, Any]:
        """JSON-able state (for checkpoints)."""
        return {"name": self.name}

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`get_state` output."""
        if state.get("name") != self.name:
            raise ValueError(
                f"checkpoint strategy is {state.get('name')!r}, this run uses {self.name!r}"
            )

    def describe(self) -> dict[str, Any]:
        """Parameters, for summaries."""
        return {"strategy": self.name}


class NoFeedback(Strategy):
    """The static Student: never asks."""

    name = "none"

    def wants(self, uncertainty: float) -> bool:
        return False

    def wants_block(self, uncertainty: np.ndarray) -> np.ndarray:
        return np.zeros(len(uncertainty), dtype=bool)


class UncertaintyFeedback(Strategy):
    """Ask when ``uncertainty >= tau`` (NaN uncertainty never asks)."""

    name = "uncertainty"
    needs_uncertainty = True

    def __init__(self, tau: float):
        tau = float(tau)
        if not np.isfinite(tau) or tau < 0:
            raise ValueError(f"tau must be a finite number >= 0, got {tau}")
        self.tau = tau

    def wants(self, uncertainty: float) -> bool:
        return bool(uncertainty >= self.tau)

    def wants_block(self, uncertainty: np.ndarray) -> np.ndarray:
        return np.asarray(uncertainty) >= self.tau

    def describe(self) -> dict[str, Any]:
        return {"strategy": self.name, "tau": self.tau}


class RandomFeedback(Strategy):
    """Ask with probability ``p`` per scored step; one uniform draw per step.

    Draws come from ``numpy.random.default_rng(seed)`` in blocks; a block of n draws is
    the same sequence as n single draws, so the per-step loop and the block replay
    see the same numbers.
    """

    name = "random"
    _CHUNK = 4096

    def __init__(self, p: float, seed: int | np.random.SeedSequence = 0):
        p = float(p)
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"random feedback probability p must be in [0, 1], got {p}")
        self.p = p
        self._rng = np.random.default_rng(seed)
        self._buf = np.empty(0)
        self._pos = 0

    def _ensure(self, n: int) -> None:
        left = self._buf.size - self._pos
        if left < n:
            more = self._rng.random(max(self._CHUNK, n - left))
            self._buf = np.concatenate([self._buf[self._pos :], more])
            self._pos = 0

    def wants(self, uncertainty: float) -> bool:
        self._ensure(1)
        u = self._buf[self._pos]
        self._pos += 1
        return bool(u < self.p)

    def wants_block(self, uncertainty: np.ndarray) -> np.ndarray:
        n = len(uncertainty)
        self._ensure(n)
        return self._buf[self._pos : self._pos + n] < self.p

    def advance(self, n: int) -> None:
        self._ensure(n)
        self._pos += n

    def get_state(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "rng": self._rng.bit_generator.state,
            # the drawn but unused numbers, exactly (repr of a float64 round-trips)
            "buffer": [float(v) for v in self._buf[self._pos :]],
        }

    def set_state(self, state: dict[str, Any]) -> None:
        super().set_state(state)
        self._rng.bit_generator.state = state["rng"]
        self._buf = np.asarray(state["buffer"], dtype=np.float64)
        self._pos = 0

    def describe(self) -> dict[str, Any]:
        return {"strategy": self.name, "p": self.p}


def make_strategy(
    name: str, *, tau: float = 0.01, p: float = 0.01, seed: int | np.random.SeedSequence = 0
) -> Strategy:
    """Build a strategy by name: ``none``, ``uncertainty`` (``tau``), ``random`` (``p``)."""
    if name == "none":
        return NoFeedback()
    if name == "uncertainty":
        return UncertaintyFeedback(tau)
    if name == "random":
        return RandomFeedback(p, seed)
    expected = ", ".join(STRATEGIES)
    raise ValueError(f"unknown feedback strategy {name!r} (expected one of {expected})")
