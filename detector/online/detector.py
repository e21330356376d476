"""The online detector: one 50 Hz sample in; anomaly score, uncertainty and "ask?" out.

This is the deployed half of the method (DESIGN.md section 3, step 6). Per step:

1. the sample (a dict ``{channel: value}`` or an array in ``student.channels`` order)
   is checked and filled by the missing-value rule below;
2. answers of a late operator that arrive at this step are applied (before scoring);
3. the Student's stream turns the last L samples into features ``x``;
   ``score = x^T w`` and ``uncertainty = sigma^2 x^T P x`` from the RLS head (the
   latter through :class:`faultbed.models.uncertainty.StreamingUncertainty`, which reads only
   the part of a float32 factor of P that the features that changed touch: equal to
   the dense float64 value within float32 rounding, relative 1e-5 at worst);
4. the feedback strategy says whether it wants an answer; the detector **asks** only
   if the operator also accepts (budget, one question at a time for a late one);
5. an answer ``v`` in [0, 1] updates the head with ``y = student.answer_to_target(v)``
   on the features of the step that was asked. Without an answer the head is frozen:
   no update of ``w`` or ``P`` happens on a step that does not ask (the paper's rule:
   the O(k^2) P update only when uncertainty >= tau).

Rules and values, documented:

- **Warm-up.** Until L samples have been seen there are no features: the score and
  the uncertainty are NaN and the detector never asks.
- **Missing values.** A channel missing from a dict sample, or a non-finite value
  (NaN such as GNSS without a fix, or +-inf), holds that channel's last valid value;
  before any valid value it is passed on as NaN and the Student's stream applies its
  own rule (the training mean, see :mod:`faultbed.models.preprocess`). So no NaN ever reaches
  the features, and features that are not finite anyway are never scored nor learned
  from (the step gets a NaN score; ``stats["nonfinite_features"]`` counts them): the
  head's ``w`` and ``P`` cannot be corrupted by input.
- **Bad samples** (wrong shape, unknown channel, a value that is not a number) raise
  ``ValueError`` naming the channel or the shape; the detector state is unchanged.
- **Memory.** The stream keeps its own ring of L samples; the detector keeps a
  second, preallocated ring of the last L *filled raw* samples so that a checkpoint
  can rebuild the stream exactly (push them into a fresh stream). Nothing grows per
  step; features of asked steps wait in a preallocated table of ``max_pending`` rows.
  The uncertainty tracker, built at the first scored step, holds a float32 factor of
  P (k^2 / 2 floats: 8 MB at k = 2,027) and, while it factors P again, a float64
  work space that starts at 9/16 of P and shrinks; its state goes into checkpoints.
- **No torch.** Importing this module imports neither torch nor granite-tsfm.

Without an operator (a person in the loop) ``step`` only reports ``ask``, and
:meth:`OnlineDetector.feedback` applies an answer whenever it comes, to the latest
question (or a given step's); up to ``max_pending`` questions wait, the oldest is
dropped beyond. With a simulated operator (``faultbed.detector.online.operators``) ``step`` needs the
step's ground-truth ``label`` and runs the whole exchange itself.

:meth:`OnlineDetector.replay` is the fast path for long streams: it takes the
features of every step, computed once (the expensive MiniRocket pass, e.g.
``student.stream_features``), and runs the same protocol block by block. The
uncertainty needs ``x^T P x``: the replay computes ``x^T P_0 x`` of every row once
(:func:`quadratic_forms`, shareable between replays from the same head: a tau sweep
costs one such pass), and after m answers evaluates
``alpha x^T P_0 x + gamma ||x||^2 + sum_i beta_i (h_i^T x)^2`` (the RLS update of P
is rank one plus a scaling and an identity term, for every variant), O(m k) per
row instead of O(k^2). It asks at the same steps, applies the same answers and ends
in the same head state, bit for bit, as the per-sample loop; scores agree to
float64 rounding, uncertainties to the loop's float32 rounding (tested). A step
whose uncertainty lies within that rounding of tau could in principle be decided
differently by the two paths; it never happened in the tests.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from faultbed.detector.online.operators import Answer, SimulatedOperator
from faultbed.detector.online.strategies import Strategy, make_strategy
from faultbed.models.preprocess import forward_fill
from faultbed.models.uncertainty import StreamingUncertainty
from numba import njit

__all__ = ["OnlineDetector", "ReplayResult", "StepResult", "quadratic_forms"]

# Replay block sizes: grow while nothing is asked, shrink back after a question.
_BLOCK_MIN = 16
_BLOCK_MAX = 512


@dataclass(frozen=True)
class StepResult:
    """What one step reports.

    Attributes
    ----------
    step : int
        Index of the step in the stream (0-based, counted since the detector started).
    score : float
        Anomaly score ``x^T w`` (higher = more anomalous); NaN during warm-up.
    uncertainty : float
        ``sigma^2 x^T P x``; NaN during warm-up.
    ask : bool
        Whether the detector asked the operator at this step.
    answers : tuple of Answer
        Operator answers applied during this step (late ones for earlier steps, then
        the immediate answer to this step's question).
    """

    step: int
    score: float
    uncertainty: float
    ask: bool
    answers: tuple[Answer, ...] = ()


@dataclass
class ReplayResult:
    """Per-step output of :meth:`OnlineDetector.replay` (arrays of length T)."""

    score: np.ndarray
    uncertainty: np.ndarray
    asked: np.ndarray
    answer: np.ndarray
    stats: dict[str, int] = field(default_factory=dict)

    @property
    def interventions(self) -> int:
        """Number of questions asked."""
        return int(self.asked.sum())


class OnlineDetector:
    """A Student deployed online, with a feedback strategy and an optional operator.

    Parameters
    ----------
    student : models.student.Student
        The distilled Student; its head is updated in place by answers.
    strategy : Strategy or str
        ``"none"``, ``"uncertainty"``, ``"random"`` or a :class:`~detector.online.strategies.Strategy`.
    operator : SimulatedOperator, optional
        A simulated operator answering from ground truth; without one, answers come
        through :meth:`feedback`.
    tau, p, seed :
        Parameters of a strategy given by name (``seed`` drives random feedback).
    max_pending : int
        Questions that may wait for :meth:`feedback` at once (no operator).
    on_answer : callable, optional
        Called with every operator answer before it is applied and returns the
        answer to apply (the answer journal hooks in here).
    """

    def __init__(
        self,
        student: Any,
        strategy: Strategy | str = "none",
        operator: SimulatedOperator | None = None,
        *,
        tau: float = 0.01,
        p: float = 0.01,
        seed: int | np.random.SeedSequence = 0,
        max_pending: int = 16,
        on_answer: Callable[[Answer], Answer] | None = None,
    ):
        self.student = student
        self.strategy = (
            make_strategy(strategy, tau=tau, p=p, seed=seed)
            if isinstance(strategy, str)
            else strategy
        )
        self.operator = operator
        self.on_answer = on_answer
        self.channels: tuple[str, ...] = tuple(student.channels)
        self.window = int(student.config.window)
        self._index = {name: i for i, name in enumerate(self.channels)}
        n_ch = len(self.channels)
        self._stream = student.stream()
        self._x = np.empty(n_ch)
        self._last = np.full(n_ch, np.nan)
        self._ring = np.zeros((self.window, n_ch))
        self._n_seen = 0
        self.step_index = 0
        cap = operator.max_pending if operator is not None else int(max_pending)
        if cap < 1:
            raise ValueError(f"max_pending must be >= 1, got {cap}")
        self._pend_step = np.full(cap, -1, dtype=np.int64)
        self._pend_x: np.ndarray | None = None  # (cap, F), allocated at the first ask
        self._unc: StreamingUncertainty | None = None  # built at the first scored step
        self._lowrank: _LowRankQuadratic | None = None  # during a replay only
        self.stats = {
            "scored": 0,
            "queries": 0,
            "answers": 0,
            "refused_budget": 0,
            "refused_pending": 0,
            "dropped_questions": 0,
            "nonfinite_features": 0,
        }

    # ------------------------------------------------------------------ samples
    @property
    def head(self) -> Any:
        """The Student's RLS head (updated in place by answers)."""
        return self.student.head

    def _parse(self, sample: Mapping[str, float] | np.ndarray) -> np.ndarray:
        x = self._x
        if isinstance(sample, Mapping):
            vals = np.full(x.size, np.nan)
            for name, value in sample.items():
                i = self._index.get(name)
                if i is None:
                    raise ValueError(
                        f"unknown channel {name!r}: the Student reads {', '.join(self.channels)}"
                    )
                try:
                    vals[i] = float(value)
                except (TypeError, ValueError):
                    raise ValueError(f"channel {name!r}: {value!r} is not a number") from None
            x[:] = vals
            return x
        try:
            a = np.asarray(sample, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError("sample is not an array of numbers") from None
        if a.shape != (x.size,):
            raise ValueError(
                f"sample has shape {a.shape}, expected ({x.size},) in the order of student.channels"
            )
        x[:] = a
        return x

    def _fill(self, x: np.ndarray) -> None:
        _hold_last(x, self._last, self._ring[self._n_seen % self.window])
        self._n_seen += 1

    # ------------------------------------------------------------------ the step
    def step(
        self, sample: Mapping[str, float] | np.ndarray, label: float | None = None
    ) -> StepResult:
        """Process one sample; see the module docstring for the rules.

        Parameters
        ----------
        sample : dict or (C,) array
            One 50 Hz sample of the Student's channels.
        label : float, optional
            Ground truth of this step (0/1); needed when a simulated operator is
            attached and the detector asks.
        """
        k = self.step_index
        x = self._parse(sample)
        if self.operator is not None and label is None and self.strategy.name != "none":
            raise ValueError(f"step {k}: a simulated operator needs the step's ground-truth label")
        self._fill(x)
        applied: list[Answer] = []
        if self.operator is not None:
            for a in self.operator.due(k):
                applied.append(self._apply(a))
        feats = self._stream.push(x)
        score = uncertainty = float("nan")
        ask = False
        if feats is not None:
            score, uncertainty = self._evaluate(feats)
            if not np.isfinite(score):
                self.stats["nonfinite_features"] += 1
            else:
                self.stats["scored"] += 1
                if self.strategy.wants(uncertainty) and self._accepts():
                    ask = True
                    self._ask(k, feats)
                    if self.operator is not None:
                        a = self.operator.query(k, label)
                        if a is not None:
                            applied.append(self._apply(a))
        self.step_index = k + 1
        return StepResult(k, score, uncertainty, ask, tuple(applied))

    def _evaluate(self, feats: np.ndarray) -> tuple[float, float]:
        """(score, uncertainty) of the newest features; NaN, NaN if any is not finite."""
        head = self.head
        unc = self._unc
        if unc is None or unc.head is not head:
            if not hasattr(head, "scaled_parts"):  # another kind of head: dense
                if not np.all(np.isfinite(feats)):
                    return float("nan"), float("nan")
                return float(head.predict(feats)), float(head.uncertainty(feats))
            unc = self._unc = StreamingUncertainty(head, self._change_order())
        return unc.evaluate(feats, head.w)

    def _change_order(self) -> np.ndarray:
        """Features by how often they are expected to change between steps: the level
        block (every step), then the rest as laid out, the constant last. The tracker
        replaces this by counted changes after its first few hundred steps."""
        k = int(self.head.k)
        layout = getattr(self.student, "layout", None)
        if layout is None or layout.n_features != k:
            return np.arange(k)
        # The layout is [MiniRocket | level block | constant].
        level = np.arange(layout.level_start, layout.constant_index)
        return np.r_[level, np.arange(layout.level_start), layout.constant_index].astype(np.int64)

    def _accepts(self) -> bool:
        if self.operator is None:
            return True
        why = self.operator.refusal()
        if why is not None:
            self.stats[f"refused_{why}"] += 1
            return False
        return True

    def _ask(self, k: int, feats: np.ndarray) -> None:
        if self._pend_x is None:
            self._pend_x = np.zeros((self._pend_step.size, feats.size))
        free = np.flatnonzero(self._pend_step < 0)
        if free.size:
            slot = int(free[0])
        else:  # only without an operator (one accepts no more than it can hold)
            slot = int(np.argmin(self._pend_step))
            self.stats["dropped_questions"] += 1
        self._pend_step[slot] = k
        self._pend_x[slot] = feats
        self.stats["queries"] += 1

    def _apply(self, answer: Answer) -> Answer:
        if self.on_answer is not None:
            answer = self.on_answer(answer)
        self._learn(answer.query_step, answer.value)
        return answer

    def _learn(self, step: int, value: float) -> None:
        value = float(value)
        if not (np.isfinite(value) and 0.0 <= value <= 1.0):
            raise ValueError(f"operator answer for step {step} must be in [0, 1], got {value}")
        hit = np.flatnonzero(self._pend_step == step)
        if hit.size == 0:
            raise ValueError(f"no question of step {step} is waiting for an answer")
        slot = int(hit[0])
        y = float(self.student.answer_to_target(value))
        if not np.isfinite(y):
            raise ValueError(f"answer {value} maps to a non-finite target {y}")
        change = self.head.update(self._pend_x[slot], y)
        if self._lowrank is not None:
            self._lowrank.on_update(change)
        if self._unc is not None and self._unc.head is self.head:
            self._unc.on_update(change)
        self._pend_step[slot] = -1
        self.stats["answers"] += 1

    def feedback(self, value: float, step: int | None = None) -> None:
        """Apply an operator's answer ``value`` in [0, 1] (0 nominal, 1 fault).

        It goes to the question of ``step``, by default the latest one still waiting.

        Raises
        ------
        ValueError
            When no such question waits, or the value is not in [0, 1].
        """
        if step is None:
            if not (self._pend_step >= 0).any():
                raise ValueError("no question is waiting for an answer")
            step = int(self._pend_step.max())
        self._learn(int(step), value)

    @property
    def pending_steps(self) -> list[int]:
        """Steps whose question still waits for an answer, oldest first."""
        return sorted(int(s) for s in self._pend_step if s >= 0)

    # ------------------------------------------------------------------ replay
    def replay(
        self,
        features: np.ndarray,
        labels: np.ndarray | None = None,
        *,
        with_uncertainty: bool = True,
        prior_q: np.ndarray | None = None,
    ) -> ReplayResult:
        """Run the protocol over precomputed features of T consecutive steps.

        Parameters
        ----------
        features : (T, F) array
            The Student's features of each step, as its stream would give them; a
            row with any non-finite value (e.g. NaN during warm-up) is not scored.
        labels : (T,) array, optional
            Ground truth per step; needed with a simulated operator.
        with_uncertainty : bool
            False skips the O(k^2)-per-step uncertainty where the strategy does not
            read it (``none``, ``random``): ``uncertainty`` is then all NaN, and a
            static replay costs one ``X w``. Ignored for ``uncertainty`` feedback.
        prior_q : (T,) array, optional
            ``x^T P x`` of every row with the head's P at the start of the replay
            (:func:`quadratic_forms`), to share that O(k^2 T) pass between replays
            of one stream from the same head (a tau sweep, the RLS variants). It is
            checked on a few rows; computed here when not given.

        Returns
        -------
        ReplayResult
            ``answer[k]`` is the answer applied to the question of step k (NaN if
            none, or still on its way at the end).

        Notes
        -----
        The stream's sample ring is not touched: replay stands for whole streams,
        it does not continue the one fed to :meth:`step`. The step counter, the
        head, the strategy and the operator advance exactly as ``T`` calls of
        :meth:`step` would move them.
        """
        X = np.asarray(features)
        if X.ndim != 2:
            raise ValueError(f"features must be a (T, F) array, got shape {X.shape}")
        T = X.shape[0]
        if labels is not None:
            labels = np.asarray(labels, dtype=np.float64)
            if labels.shape != (T,):
                raise ValueError(f"labels have shape {labels.shape}, expected ({T},)")
        if self.operator is not None and labels is None and self.strategy.name != "none":
            raise ValueError("replay with a simulated operator needs the ground-truth labels")
        base = self.step_index
        score = np.full(T, np.nan)
        unc = np.full(T, np.nan)
        asked = np.zeros(T, dtype=bool)
        answer = np.full(T, np.nan)
        valid = np.empty(T, dtype=bool)
        for a in range(0, T, 4096):  # in chunks: no (T, F) temporary for a long stream
            valid[a : a + 4096] = np.isfinite(X[a : a + 4096]).all(axis=1)
        need_u = bool(with_uncertainty or self.strategy.needs_uncertainty)
        self._lowrank = _LowRankQuadratic(self.head, X, valid, prior_q) if need_u else None

        def apply_due(step_global: int) -> None:
            for a in self.operator.due(step_global):
                a = self._apply(a)
                if 0 <= a.query_step - base < T:
                    answer[a.query_step - base] = a.value

        k = 0
        block = _BLOCK_MIN
        while k < T:
            if self.operator is not None:
                apply_due(base + k)
            end = min(T, k + block)
            if self.operator is not None:
                nxt = self.operator.next_arrival()
                if nxt is not None and nxt - base < end:
                    end = max(k + 1, nxt - base)
            rows = k + np.flatnonzero(valid[k:end])
            k_next, n_asked = end, 0
            if rows.size:
                k_next, n_asked = self._replay_block(
                    X, rows, labels, base, score, unc, asked, answer, end
                )
            k = k_next
            block = min(2 * block, _BLOCK_MAX) if n_asked == 0 else max(_BLOCK_MIN, block)
        self._lowrank = None
        self.step_index = base + T
        return ReplayResult(score, unc, asked, answer, dict(self.stats))

    def _replay_block(
        self,
        X: np.ndarray,
        rows: np.ndarray,
        labels: np.ndarray | None,
        base: int,
        score: np.ndarray,
        unc: np.ndarray,
        asked: np.ndarray,
        answer: np.ndarray,
        end: int,
    ) -> tuple[int, int]:
        """Scored rows of one block: decisions, questions and immediate answers.

        ``x^T P x`` of the block comes from :class:`_LowRankQuadratic` (the start's
        quadratic forms plus the updates since, O(k) per update and row); after an
        immediate answer the rest of the block is evaluated again with the updated
        head. Returns the next step to process and the questions asked.
        """
        head, op, lr = self.head, self.operator, self._lowrank
        Xb = np.ascontiguousarray(X[rows], dtype=np.float64)
        s = Xb @ np.asarray(head.w, dtype=np.float64)
        n, pos, n_asked = rows.size, 0, 0
        while pos < n:
            if lr is None:
                q = u = np.full(n - pos, np.nan)
            else:
                q = lr.quadratic(rows[pos:], Xb[pos:])
                u = float(head.sigma2) * q
            wants = self.strategy.wants_block(u)
            refusal = op.refusal() if op is not None else None
            hit = np.flatnonzero(wants)
            if refusal is not None or hit.size == 0:
                score[rows[pos:]], unc[rows[pos:]] = s[pos:], u
                self.strategy.advance(n - pos)
                self.stats["scored"] += n - pos
                if refusal is not None:
                    self.stats[f"refused_{refusal}"] += int(hit.size)
                return end, n_asked
            i = int(hit[0])
            j = pos + i  # the asking row, in block coordinates
            score[rows[pos : j + 1]], unc[rows[pos : j + 1]] = s[pos : j + 1], u[: i + 1]
            self.strategy.advance(i + 1)
            self.stats["scored"] += i + 1
            r = int(rows[j])
            asked[r] = True
            n_asked += 1
            self._ask(base + r, Xb[j])
            pos = j + 1
            if op is None:
                continue
            a = op.query(base + r, labels[r])
            if a is None:  # a late answer: its arrival cuts the block (outer loop)
                return r + 1, n_asked
            a = self._apply(a)
            answer[r] = a.value
            if pos < n:
                s[pos:] = Xb[pos:] @ np.asarray(head.w, dtype=np.float64)
        return end, n_asked

    def replay_samples(
        self,
        samples: np.ndarray,
        labels: np.ndarray | None = None,
        *,
        with_uncertainty: bool = True,
        prior_q: np.ndarray | None = None,
    ) -> ReplayResult:
        """:meth:`replay` on raw samples that continue this detector's stream.

        The features of the T samples are computed in one batch (the Student's
        ``stream_features``, bit-identical to its stream) from the detector's last L
        samples plus these, with the same missing-value rule as :meth:`step`; the
        sample state (ring, last valid values, stream) then moves on, so ``step``,
        ``replay_samples`` and checkpoints can follow in any order.

        Parameters
        ----------
        samples : (T, C) array
            Raw samples in ``student.channels`` order (NaN allowed).
        labels, with_uncertainty :
            As in :meth:`replay`.
        """
        x = np.asarray(samples, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != len(self.channels):
            raise ValueError(
                f"samples have shape {x.shape}, expected (T, {len(self.channels)}) in the "
                "order of student.channels"
            )
        x = np.where(np.isfinite(x), x, np.nan)
        filled = forward_fill(np.vstack([self._last[None, :], x]), fill=np.nan)[1:]
        n_keep = min(self._n_seen, self.window)
        order = np.arange(self._n_seen - n_keep, self._n_seen) % self.window
        history = np.vstack([self._ring[order], filled])
        feats = self.student.stream_features(history)[n_keep:]
        result = self.replay(feats, labels, with_uncertainty=with_uncertainty)
        if filled.shape[0]:
            ok = np.isfinite(filled[-1])
            self._last[ok] = filled[-1][ok]
            tail = history[-self.window :]
            n_seen = self._n_seen + filled.shape[0]
            self._rebuild_stream(tail, n_seen)
        return result

    def _rebuild_stream(self, rows: np.ndarray, n_seen: int) -> None:
        """A fresh stream fed with the last ``len(rows)`` filled samples (exact: the
        Student's features depend on the last L samples only)."""
        self._stream = self.student.stream()
        self._ring[:] = 0.0
        for j, row in enumerate(rows):
            self._stream.push(row.copy())
            self._ring[(n_seen - rows.shape[0] + j) % self.window] = row
        self._n_seen = n_seen

    # ------------------------------------------------------------------ state
    def get_state(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Everything needed to continue exactly: arrays and JSON-able metadata."""
        n_keep = min(self._n_seen, self.window)
        order = (np.arange(self._n_seen - n_keep, self._n_seen)) % self.window
        arrays = {f"head.{k}": np.asarray(v) for k, v in self.head.to_arrays(prefix="").items()}
        arrays.update(
            {
                "ring": self._ring[order].copy(),
                "last_valid": self._last.copy(),
                "pending_step": self._pend_step.copy(),
            }
        )
        if self._pend_x is not None:
            arrays["pending_x"] = self._pend_x.copy()
        if self._unc is not None and self._unc.head is self.head:
            arrays.update(self._unc.get_state(prefix="unc."))
        meta = {
            "step_index": self.step_index,
            "n_seen": self._n_seen,
            "channels": list(self.channels),
            "strategy": self.strategy.get_state(),
            "operator": None if self.operator is None else self.operator.get_state(),
            "stats": dict(self.stats),
        }
        return arrays, meta

    def set_state(self, arrays: Mapping[str, np.ndarray], meta: Mapping[str, Any]) -> None:
        """Restore :meth:`get_state` output (the stream is rebuilt from the ring)."""
        if list(meta["channels"]) != list(self.channels):
            raise ValueError("checkpoint was made for a Student with other channels")
        if (meta["operator"] is None) != (self.operator is None):
            raise ValueError("checkpoint and this run disagree on having an operator")
        head = {k[5:]: np.asarray(v) for k, v in arrays.items() if k.startswith("head.")}
        self.student.head = type(self.head).from_arrays(head, prefix="")
        self.strategy.set_state(meta["strategy"])
        if self.operator is not None:
            self.operator.set_state(meta["operator"])
        ring = np.asarray(arrays["ring"], dtype=np.float64)
        n_seen = int(meta["n_seen"])
        if ring.shape != (min(n_seen, self.window), len(self.channels)):
            raise ValueError(f"checkpoint ring has shape {ring.shape}")
        self._rebuild_stream(ring, n_seen)
        self._last[:] = arrays["last_valid"]
        pend = np.asarray(arrays["pending_step"], dtype=np.int64)
        if pend.shape != self._pend_step.shape:
            raise ValueError("checkpoint holds a different number of pending questions")
        self._pend_step[:] = pend
        self._pend_x = (
            np.array(arrays["pending_x"], dtype=np.float64) if "pending_x" in arrays else None
        )
        self._unc = None
        if "unc.R" in arrays:
            self._unc = StreamingUncertainty.from_state(self.head, arrays, prefix="unc.")
        self.step_index = int(meta["step_index"])
        self.stats = {k: int(v) for k, v in meta["stats"].items()}


def quadratic_forms(P: np.ndarray, X: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
    """``x^T P x`` of every row of ``X`` (NaN where ``valid`` is False), in blocks.

    One O(k^2) pass per row: what a replay would otherwise redo for every tau.
    """
    P = np.asarray(P, dtype=np.float64)
    X = np.asarray(X)
    T = X.shape[0]
    if valid is None:
        valid = np.isfinite(X).all(axis=1)
    out = np.full(T, np.nan)
    for a in range(0, T, 2048):
        m = valid[a : a + 2048]
        if m.any():
            Xb = np.asarray(X[a : a + 2048][m], dtype=np.float64)
            out[a : a + 2048][m] = np.einsum("ij,ij->i", Xb @ P, Xb)
    return out


class _LowRankQuadratic:
    """``x^T P x`` along a replay, from the start's quadratic forms and the updates.

    Every RLS update moves P to ``f (P - h h^T / den) + b I``
    (:class:`faultbed.models.rls.RankOneChange`), so after m of them, exactly::

        P = alpha P_0 + gamma I + sum_i beta_i h_i h_i^T

    and ``x^T P x = alpha q0(x) + gamma ||x||^2 + sum_i beta_i (h_i^T x)^2`` with
    ``q0(x) = x^T P_0 x`` computed once for the whole stream. A block of n rows then
    costs O(n m k) instead of O(n k^2). When m reaches ``cap`` the current P becomes
    the new P_0 (the quadratic forms of the rows not yet replayed are recomputed).
    """

    def __init__(self, head: Any, X: np.ndarray, valid: np.ndarray, prior_q: np.ndarray | None):
        self.head, self.X, self.valid = head, X, valid
        P = np.asarray(head.P, dtype=np.float64)
        k = P.shape[0]
        if prior_q is None:
            self.q0 = quadratic_forms(P, X, valid)
        else:
            self.q0 = np.asarray(prior_q, dtype=np.float64)
            if self.q0.shape != (X.shape[0],):
                raise ValueError(f"prior_q has shape {self.q0.shape}, expected ({X.shape[0]},)")
            probe = np.flatnonzero(valid)[:: max(1, int(valid.sum()) // 4)][:4]
            ref = quadratic_forms(P, X[probe])
            if not np.allclose(self.q0[probe], ref, rtol=1e-9, atol=1e-300):
                raise ValueError("prior_q does not hold x^T P x of this head's P")
        self.cap = max(64, k // 4)
        self.H = np.zeros((self.cap, k))
        self.beta = np.zeros(self.cap)
        self.m = 0
        self.alpha, self.gamma = 1.0, 0.0
        self.next_row = 0

    def quadratic(self, rows: np.ndarray, Xb: np.ndarray) -> np.ndarray:
        """``x^T P x`` of the given rows (their float64 features ``Xb``)."""
        if rows.size:
            self.next_row = int(rows[0])
        q = self.alpha * self.q0[rows]
        if self.gamma:
            q += self.gamma * np.einsum("ij,ij->i", Xb, Xb)
        if self.m:
            Z = Xb @ self.H[: self.m].T
            q += (Z * Z) @ self.beta[: self.m]
        return q

    def on_update(self, change: Any) -> None:
        """Take in one update of the head."""
        f, b, den = float(change.f), float(change.b), float(change.den)
        if self.m == self.cap:  # rebase on the current P (it already holds this update)
            rest = np.zeros(self.X.shape[0], dtype=bool)
            rest[self.next_row :] = self.valid[self.next_row :]
            self.q0 = quadratic_forms(self.head.P, self.X, rest)
            self.m, self.alpha, self.gamma = 0, 1.0, 0.0
            return
        self.alpha *= f
        self.gamma = f * self.gamma + b
        self.beta[: self.m] *= f
        if np.isfinite(den):
            self.H[self.m] = change.h
            self.beta[self.m] = -f / den
            self.m += 1


@njit(cache=True)
def _hold_last(x, last, ring_row):
    """Non-finite values of ``x`` take the channel's last valid one (NaN before any);
    ``last`` learns the valid ones; the filled ``x`` goes to ``ring_row``. One compiled
    call: a handful of small numpy calls here cost more than the whole step's work."""
    for j in range(x.shape[0]):
        if np.isfinite(x[j]):
            last[j] = x[j]
        else:
            x[j] = last[j]
        ring_row[j] = x[j]
