"""Feedback strategies: when does the online detector want to ask the operator?

Three strategies, the paper's comparison (docs/method.md, steps 6-7):

- ``none``: the static Student, it never asks, the head never changes;
- ``uncertainty``: ask when the uncertainty ``sigma^2 x^T P x`` is at least ``tau``
  (the paper's method; ``tau = 0`` asks at every step);
- ``random``: ask with probability ``p`` at each step (1% in the paper), seeded;
- ``scheduled``: ask at given scored steps. The evaluation uses it for random
  feedback at an exact budget (:func:`random_schedule`: ``round(p * n)`` of the ``n``
  scored steps, drawn without replacement, so "p of the scored steps" is what is
  answered whatever the operator) and to give a baseline the very steps another
  strategy asked at.

A strategy is consulted once per *scored* step (a step with features, that is after
the L-sample warm-up), and only says whether it *wants* to ask; the detector asks
only if the operator also accepts (see :mod:`faultbed.detector.online.operators`). The random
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
    "ScheduledFeedback",
    "Strategy",
    "UncertaintyFeedback",
    "make_strategy",
    "random_schedule",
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


class ScheduledFeedback(Strategy):
    """Ask at the scored steps where ``mask`` is True (``mask[i]``: the i-th scored step).

    Examples
    --------
    >>> s = ScheduledFeedback([False, True, False, True])
    >>> s.wants_block(np.zeros(3)).tolist()
    [False, True, False]
    >>> s.advance(3); [s.wants(0.0), s.wants(0.0)]
    [True, False]
    """

    name = "scheduled"

    def __init__(self, mask: np.ndarray | list[bool]):
        self.mask = np.asarray(mask, dtype=bool).reshape(-1)
        self._pos = 0

    def wants(self, uncertainty: float) -> bool:
        v = bool(self._pos < self.mask.size and self.mask[self._pos])
        self._pos += 1
        return v

    def wants_block(self, uncertainty: np.ndarray) -> np.ndarray:
        out = np.zeros(len(uncertainty), dtype=bool)
        seg = self.mask[self._pos : self._pos + out.size]
        out[: seg.size] = seg
        return out

    def advance(self, n: int) -> None:
        self._pos += int(n)

    def get_state(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "pos": self._pos,
            "n": int(self.mask.size),
            "at": np.flatnonzero(self.mask).tolist(),
        }

    def set_state(self, state: dict[str, Any]) -> None:
        super().set_state(state)
        mask = np.zeros(int(state["n"]), dtype=bool)
        mask[np.asarray(state["at"], dtype=np.int64)] = True
        self.mask, self._pos = mask, int(state["pos"])

    def describe(self) -> dict[str, Any]:
        return {"strategy": self.name, "asks": int(self.mask.sum())}


def random_schedule(
    scored: np.ndarray, p: float, delay_steps: int, seed: int | np.random.SeedSequence
) -> np.ndarray:
    """Mask over the scored steps for random feedback that is answered ``p`` of the time.

    Parameters
    ----------
    scored : (T,) bool array
        The steps that are scored (have features).
    p : float
        Share of the scored steps to ask, in [0, 1].
    delay_steps : int
        The operator's delay: steps whose answer would arrive after the stream's end
        are never drawn, so every question asked is answered.
    seed : int or SeedSequence

    Returns
    -------
    (n_scored,) bool array
        ``round(p * n_scored)`` True entries, drawn without replacement (uniformly
        among the eligible scored steps); for :class:`ScheduledFeedback`.

    Examples
    --------
    >>> m = random_schedule(np.ones(1000, dtype=bool), 0.01, 0, seed=0)
    >>> int(m.sum()), m.size
    (10, 1000)
    """
    scored = np.asarray(scored, dtype=bool)
    if not 0.0 <= float(p) <= 1.0:
        raise ValueError(f"random feedback share p must be in [0, 1], got {p}")
    T = scored.size
    idx = np.flatnonzero(scored)
    eligible = np.flatnonzero(idx + int(delay_steps) < T)
    n = round(float(p) * idx.size)
    if n > eligible.size:
        raise ValueError(
            f"p = {p} asks {n} questions but only {eligible.size} scored steps can be "
            "answered before the stream ends"
        )
    pick = np.random.default_rng(seed).choice(eligible, size=n, replace=False)
    mask = np.zeros(idx.size, dtype=bool)
    mask[pick] = True
    return mask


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
