"""Simulated operators: they answer the detector's questions from the ground truth.

An answer is 0 (nominal) or 1 (fault): the recording's label at the queried step.

- ``instant`` (also ``oracle``): the exact label, at once;
- ``noisy``: the label flipped with probability ``flip_prob`` (one seeded uniform draw
  per answer, in query order);
- ``late``: the exact label, arriving ``delay_s`` seconds (``round(delay_s * rate)``
  steps) after the question. Its queue rule is ``max_pending``: with 1 it answers one
  question at a time and takes no new one meanwhile (the detector's wish to ask is
  then refused, not queued: counted as ``refused_pending``); with n it holds up to
  n questions at once, each answered ``delay_s`` after it was asked;
- every operator may have a ``budget``: the most answers it will ever give.

How this meets the detector's ``ask`` flag: the operator stays outside the detector;
the loops of :mod:`faultbed.detector.online.replay` ask it and feed its answers back
(:meth:`faultbed.detector.online.detector.OnlineDetector.answer`), and pass its
:meth:`SimulatedOperator.refusal` to the step:

- the detector asks at a step only if its strategy wants to **and**
  :meth:`SimulatedOperator.accepts` is true: the budget is not spent and fewer than
  ``max_pending`` questions are still unanswered (default 1: a late operator answers
  one question at a time, so the detector does not ask again every step while it
  waits). A wish that is refused leaves ``ask`` False and the head frozen; it is
  counted in ``refused_budget`` / ``refused_pending``;
- a question that is accepted always gets its answer and counts against the budget
  at the moment it is asked, so ``interventions == queries <= budget``;
- an immediate answer (delay 0) is applied in the same step, right after that step
  was scored; a late one is applied at the first step ``>= query_step + delay`` before
  that step is scored, to the features of the step that was queried. Answers still
  on their way when the stream ends are never applied (``unanswered``).

Examples
--------
>>> op = make_operator("late", delay_s=0.06, sample_rate_hz=50.0)
>>> op.query(10, 1) is None, op.accepts()
(True, False)
>>> op.due(12), op.due(13)
([], [Answer(query_step=10, arrive_step=13, value=1.0)])
>>> make_operator("oracle", budget=1).query(4, 0)
Answer(query_step=4, arrive_step=4, value=0.0)
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from faultbed.clock import SAMPLE_RATE_HZ

__all__ = ["OPERATORS", "Answer", "SimulatedOperator", "make_operator"]

OPERATORS = ("instant", "oracle", "noisy", "late")


@dataclass(frozen=True)
class Answer:
    """An operator's answer to the question asked at ``query_step``."""

    query_step: int
    arrive_step: int
    value: float


class SimulatedOperator:
    """An operator answering from ground truth, possibly noisy, late and on a budget.

    Parameters
    ----------
    name : str
        Label for summaries (``oracle``, ``noisy``, ``late``).
    flip_prob : float
        Probability that an answer is flipped (``v -> 1 - v``).
    delay_steps : int
        Steps between a question and its answer (0: immediate).
    budget : int, optional
        Most answers ever given; ``None`` is unlimited.
    max_pending : int
        Most questions awaiting an answer at once (matters only with a delay).
    seed : int or SeedSequence
        Seed of the flip draws.
    """

    def __init__(
        self,
        name: str = "oracle",
        *,
        flip_prob: float = 0.0,
        delay_steps: int = 0,
        budget: int | None = None,
        max_pending: int = 1,
        seed: int | np.random.SeedSequence = 0,
    ):
        if not 0.0 <= float(flip_prob) <= 1.0:
            raise ValueError(f"operator flip probability must be in [0, 1], got {flip_prob}")
        if int(delay_steps) != delay_steps or delay_steps < 0:
            raise ValueError(
                f"operator delay must be a whole number of steps >= 0, got {delay_steps}"
            )
        if budget is not None and (int(budget) != budget or budget < 0):
            raise ValueError(f"operator budget must be an integer >= 0, got {budget}")
        if int(max_pending) != max_pending or max_pending < 1:
            raise ValueError(f"operator max_pending must be an integer >= 1, got {max_pending}")
        self.name = name
        self.flip_prob = float(flip_prob)
        self.delay_steps = int(delay_steps)
        self.budget = None if budget is None else int(budget)
        self.max_pending = int(max_pending)
        self._rng = np.random.default_rng(seed)
        self._pending: deque[Answer] = deque()
        self.queries = 0
        self.flipped = 0

    # ---------------------------------------------------------------- protocol
    @property
    def pending(self) -> int:
        """Questions asked whose answer has not arrived yet."""
        return len(self._pending)

    @property
    def remaining(self) -> int | None:
        """Answers left in the budget (None: unlimited)."""
        return None if self.budget is None else self.budget - self.queries

    def refusal(self) -> str | None:
        """Why a question would be refused now (``"budget"``, ``"pending"``) or None."""
        if self.budget is not None and self.queries >= self.budget:
            return "budget"
        if len(self._pending) >= self.max_pending:
            return "pending"
        return None

    def accepts(self) -> bool:
        """Whether a question asked now would be taken."""
        return self.refusal() is None

    def query(self, step: int, label: float) -> Answer | None:
        """Ask about ``step`` whose ground truth is ``label`` (0 or 1).

        Returns the answer when it is immediate, else None (see :meth:`due`).

        Raises
        ------
        ValueError
            When the operator does not accept a question now, or the label is not in
            [0, 1].
        """
        why = self.refusal()
        if why is not None:
            raise ValueError(f"operator {self.name!r} refuses a question at step {step}: {why}")
        label = float(label)
        if not 0.0 <= label <= 1.0:
            raise ValueError(f"ground-truth label at step {step} must be in [0, 1], got {label}")
        value = label
        if self.flip_prob > 0.0 and self._rng.random() < self.flip_prob:
            value = 1.0 - label
            self.flipped += 1
        self.queries += 1
        answer = Answer(int(step), int(step) + self.delay_steps, value)
        if self.delay_steps == 0:
            return answer
        self._pending.append(answer)
        return None

    def due(self, step: int) -> list[Answer]:
        """Remove and return the answers arriving at or before ``step``, in query order."""
        out = []
        while self._pending and self._pending[0].arrive_step <= step:
            out.append(self._pending.popleft())
        return out

    def next_arrival(self) -> int | None:
        """Step at which the next pending answer arrives (None if none is pending)."""
        return self._pending[0].arrive_step if self._pending else None

    # ------------------------------------------------------------------- state
    def get_state(self) -> dict[str, Any]:
        """JSON-able state (for checkpoints)."""
        return {
            "name": self.name,
            "rng": self._rng.bit_generator.state,
            "pending": [[a.query_step, a.arrive_step, a.value] for a in self._pending],
            "queries": self.queries,
            "flipped": self.flipped,
        }

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`get_state` output."""
        if state.get("name") != self.name:
            raise ValueError(
                f"checkpoint operator is {state.get('name')!r}, this run uses {self.name!r}"
            )
        self._rng.bit_generator.state = state["rng"]
        self._pending = deque(Answer(int(q), int(a), float(v)) for q, a, v in state["pending"])
        self.queries = int(state["queries"])
        self.flipped = int(state["flipped"])

    def describe(self) -> dict[str, Any]:
        """Parameters, for summaries."""
        return {
            "operator": self.name,
            "flip_prob": self.flip_prob,
            "delay_steps": self.delay_steps,
            "budget": self.budget,
            "max_pending": self.max_pending,
        }


def make_operator(
    name: str,
    *,
    flip_prob: float = 0.1,
    delay_s: float = 2.0,
    budget: int | None = None,
    max_pending: int = 1,
    sample_rate_hz: float = SAMPLE_RATE_HZ,
    seed: int | np.random.SeedSequence = 0,
) -> SimulatedOperator:
    """Build a simulated operator by name: ``oracle``, ``noisy`` (``flip_prob``), ``late``
    (``delay_s``); each with an optional ``budget``."""
    if name in ("oracle", "instant"):
        return SimulatedOperator(name, budget=budget, max_pending=max_pending, seed=seed)
    if name == "noisy":
        return SimulatedOperator(
            name, flip_prob=flip_prob, budget=budget, max_pending=max_pending, seed=seed
        )
    if name == "late":
        if not np.isfinite(delay_s) or delay_s < 0:
            raise ValueError(f"operator delay must be >= 0 seconds, got {delay_s}")
        steps = round(float(delay_s) * float(sample_rate_hz))
        return SimulatedOperator(
            name, delay_steps=steps, budget=budget, max_pending=max_pending, seed=seed
        )
    raise ValueError(f"unknown operator {name!r} (expected one of {', '.join(OPERATORS)})")
