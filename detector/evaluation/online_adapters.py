"""faultbed's own online Student as an online method (``faultbed eval --online``).

:class:`StudentMethod` runs a distilled Student (``faultbed distill``) through the
online method protocol (:mod:`faultbed.detector.evaluation.online_eval`), with any
registered feedback strategy, so it is a row of the same leaderboard as a user's
method and river's learners: the protocol carries faultbed's own method unchanged.

It has the protocol's optional ``state_dict`` / ``load_state_dict``, so an interrupted
evaluation resumes it inside a stream, at the last mission seam checkpointed.

It mirrors the one-question-at-a-time operator the protocol's default is: while its
question waits for an answer it asks no other (as ``faultbed online`` does), and its
strategy is told of every question taken, its own or a random run's.

Examples
--------
In Python, with the options (the command line's ``--online`` builds a class without
arguments)::

    from faultbed.detector.evaluation.online_adapters import StudentMethod
    from faultbed.detector.evaluation.online_eval import evaluate_online
    board = evaluate_online("tiny", [(StudentMethod, {"student": "student.npz", "tau": 0.02})])
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["StudentMethod"]


class StudentMethod:
    """A saved Student and a feedback strategy, as an online method.

    Parameters
    ----------
    student : path
        A Student file written by ``faultbed distill``.
    strategy : str
        A registered strategy name or ``module:Class`` (``uncertainty`` by default;
        ``none`` gives the static Student).
    variant : str, optional
        The RLS head's forgetting variant (``paper``, ``bounded``, ``directional``;
        :mod:`faultbed.models.rls`); the saved Student's by default.
    lam : float, optional
        The head's forgetting factor in (0, 1] (1 forgets nothing); the saved
        Student's by default.
    **options
        The strategy's options (``tau``, ``p``, ``ratio``, ...; see
        :func:`~faultbed.detector.online.strategies.make_strategy`) and ``seed``.
    """

    def __init__(
        self,
        student: str | Path,
        strategy: str = "uncertainty",
        variant: str | None = None,
        lam: float | None = None,
        **options: Any,
    ):
        from faultbed.detector.online.detector import OnlineDetector
        from faultbed.detector.online.strategies import make_strategy
        from faultbed.models.student import Student

        self.student = Student.load(Path(student))
        self.name = f"faultbed Student, {strategy}"
        head = self.student.head
        if variant is not None:
            head = head.with_variant(str(variant))
            self.name += f", {variant}"
        if lam is not None:
            if isinstance(lam, bool) or not isinstance(lam, int | float) or not 0 < lam <= 1:
                raise ValueError(f"lam: expected a forgetting factor in (0, 1], got {lam!r}")
            head.lam = float(lam)  # the Student was loaded for this instance alone
            self.name += f", lam={lam:g}"
        self.student.head = head
        self.warmup = int(self.student.config.window)
        seed = options.pop("seed", 0)
        self.det = OnlineDetector(
            self.student, make_strategy(strategy, seed=seed, **options), seed=seed
        )
        self._idx: np.ndarray | None = None
        self._started = False
        self._wished = False

    def reset(self, channels: Sequence[str], units: Sequence[str], rate_hz: float) -> None:
        """A mission starts: the window starts afresh, the head carries over."""
        missing = [c for c in self.student.channels if c not in channels]
        if missing:
            raise ValueError(f"the stream lacks the Student's channel {missing[0]!r}")
        self._idx = np.array([list(channels).index(c) for c in self.student.channels])
        # A seam is where the evaluation may checkpoint, and taking the state settles
        # the head's deferred updates: settled at every seam, a checkpointed run and an
        # uninterrupted one carry the same bits.
        self.student.head.settle()
        if self._started:
            self.det.new_mission()
        self._started = True

    def score_one(self, x: np.ndarray) -> float:
        """The Student's score of this sample (NaN until its window is full)."""
        before = self.det.stats.get("refused_deferred", 0)
        # The wish is held back here and taken in wants_label: only the protocol knows
        # whether this is a run of the method's own questions.
        res = self.det.step(x[self._idx], refusal="deferred")
        self._wished = self.det.stats.get("refused_deferred", 0) > before
        return float(res.score)

    def wants_label(self) -> bool:
        """The strategy's wish, unless a question is still waiting for its answer."""
        if self._wished and not self.det.pending_steps:
            self.det.ask_now()
            return True
        return False

    def on_question(self, step: int) -> None:
        """A question was taken (a random run's): keep this step's features for it."""
        if step not in self.det.pending_steps:
            self.det.ask_now()

    def learn_one(self, step: int, y: int) -> None:
        """The operator's answer about ``step`` updates the head."""
        if step in self.det.pending_steps:
            self.det.feedback(float(y), step=step)

    def state_dict(self) -> dict[str, np.ndarray]:
        """The detector's whole state (head, window, strategy, pending question), for a
        checkpoint of the evaluation; arrays only, so it is written without pickle."""
        arrays, meta = self.det.get_state()
        state = {f"det.{k}": np.asarray(v) for k, v in arrays.items()}
        own = {"det": meta, "started": self._started, "wished": self._wished}
        state["meta"] = np.array(json.dumps(own, sort_keys=True))
        if self._idx is not None:
            state["idx"] = self._idx
        return state

    def load_state_dict(self, state: Mapping[str, np.ndarray]) -> None:
        """Continue from :meth:`state_dict`'s output (this instance built with the same
        Student and options)."""
        own = json.loads(str(state["meta"]))
        self.det.set_state({k[4:]: v for k, v in state.items() if k.startswith("det.")}, own["det"])
        self._started, self._wished = bool(own["started"]), bool(own["wished"])
        self._idx = np.asarray(state["idx"]) if "idx" in state else None
