"""``faultbed eval --online``: any online method, with questions and late answers.

The online method protocol, in the manner of river's ``learn_one`` / ``score_one``; it
names no faultbed class, so a pure-numpy class implements it
(docs/benchmark-your-online-method.md)::

    class MyMethod:
        def reset(self, channels, units, rate_hz): ...  # a mission starts
        def score_one(self, x) -> float: ...            # one (C,) sample; higher = worse
        def wants_label(self) -> bool: ...              # ask about the step just scored?
        def learn_one(self, step, y): ...               # an answer arrives

Optional: ``name`` (the leaderboard's row), ``warmup`` (steps at the start of each
mission whose score may be NaN; default 1) and ``on_question(step)``, called when the
operator takes a question about ``step`` (the method's own wish, or a random-questions
run's schedule, for which ``wants_label`` is not called), and the pair
``state_dict() -> {name: array}`` / ``load_state_dict(state)``, with which an
interrupted evaluation resumes the method inside a stream
(:mod:`~faultbed.detector.evaluation.online_checkpoints`; without it, from its last
finished stream). The runner, per test seed:

- builds a fresh instance (``cls(**options)``) for each stream: the faulty stream,
  its fault-free twins, and the validation split's fault-free recordings;
- for each mission calls ``reset(channels, units, rate_hz)``; what the method keeps
  across missions is its own choice (faultbed's Student keeps its head);
- at each step ``k`` of the stream (counted over all its missions): delivers the
  answers that have arrived (``learn_one(q, y)``: the step ``q`` asked about and its
  label 0 or 1), then ``score_one(x_k)``, then, if ``wants_label()`` and the simulated
  operator accepts a question (one at a time, with its delay, flips and budget:
  :mod:`faultbed.detector.online.operators`), asks about step ``k``. An immediate
  answer is delivered right after that step was scored; a late one before the step
  it arrives at is scored;
- runs the same class again with its questions at random steps, as many as it had answers
  on that seed (**random at equal answers**), so a method is compared with random
  feedback at its own budget, as in ``faultbed run``;
- scores everything with ``faultbed run``'s figures (:func:`~faultbed.detector.
  evaluation.protocol.method_metrics`): VUS-PR pooled and per mission, against the
  twins, asked and answered questions, question lift and onset coverage, detection
  delay and false alarms per hour at the 99.9 % quantile of the validation scores.

Every figure is a mean over test seeds with a 95 % interval. Anything a method does
wrong is one line naming it and the step: a missing method, a score that is not one
number, a NaN score past the warm-up, an exception mid-stream.
"""

from __future__ import annotations

import contextlib
import importlib
import math
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from faultbed.detector.evaluation.evaluate import Leaderboard, _aggregate, _ci
from faultbed.detector.evaluation.lifelong import (
    Occurrence,
    lifelong_metrics,
    occurrences,
    summarise_lifelong,
)
from faultbed.detector.evaluation.online_checkpoints import (
    STATE_METHODS,
    CheckpointFolder,
    Slot,
    can_resume,
    method_state,
    source_sha256,
)
from faultbed.detector.evaluation.protocol import ALARM_QUANTILE, method_metrics
from faultbed.detector.evaluation.stats import figure_ci
from faultbed.detector.evaluation.streams import SeedStream
from faultbed.detector.online.operators import make_operator
from faultbed.detector.online.strategies import random_schedule
from faultbed.detector.pipeline.dataset import Dataset, load_dataset

__all__ = [
    "METHODS",
    "OnlineLeaderboard",
    "check_online_method",
    "check_resumable",
    "evaluate_online",
    "load_method",
    "parse_method",
]

#: What every online method has (the module notes).
METHODS = ("reset", "score_one", "wants_label", "learn_one")
#: Test streams at least this long (hours) get the lifelong figures by default.
LIFELONG_FROM_H = 1.0
_QUESTION_FIELDS = (
    "asked", "answered", "dropped", "twin_asked", "question_lift", "onset_coverage"
)  # fmt: skip


def check_online_method(cls: Any, what: str) -> None:
    """ValueError naming ``what`` unless ``cls`` is a class with the protocol's methods."""
    if not isinstance(cls, type):
        raise ValueError(f"online method {what}: expected a class, got {cls!r}")
    missing = [m for m in METHODS if not callable(getattr(cls, m, None))]
    if missing:
        raise ValueError(
            f"online method {what}: has no {', '.join(m + '()' for m in missing)} "
            f"(an online method has {', '.join(METHODS)})"
        )
    has = [m for m in STATE_METHODS if callable(getattr(cls, m, None))]
    if len(has) == 1:
        other = next(m for m in STATE_METHODS if m not in has)
        raise ValueError(
            f"online method {what}: has {has[0]}() but no {other}() (a method that can be "
            "checkpointed has both)"
        )


def parse_method(spec: str) -> tuple[type, dict[str, Any]]:
    """The class and options of ``module:Class`` or ``module:Class(key=value, ...)``.

    Each value is read as a TOML value (``0.999``, ``true``, ``"a b"``); one that is
    not (a bare path such as ``runs/default/student.npz``) is kept as a string. Values
    cannot hold commas or parentheses.

    Examples
    --------
    >>> cls, opts = parse_method(
    ...     "faultbed.detector.evaluation.online_adapters:StudentMethod"
    ...     "(student=runs/s.npz, lam=0.999, strategy=none)")
    >>> cls.__name__, opts
    ('StudentMethod', {'student': 'runs/s.npz', 'lam': 0.999, 'strategy': 'none'})
    """
    import tomllib

    spec = spec.strip()
    opts: dict[str, Any] = {}
    if spec.endswith(")") and "(" in spec:
        head, _, body = spec[:-1].partition("(")
        for part in (p.strip() for p in body.split(",")):
            if not part:
                continue
            key, eq, value = part.partition("=")
            key, value = key.strip(), value.strip()
            if not eq or not key.isidentifier():
                raise ValueError(f"--online {spec!r}: expected key=value options, got {part!r}")
            if key in opts:
                raise ValueError(f"--online {spec!r}: option {key!r} given twice")
            try:
                opts[key] = tomllib.loads(f"v = {value}")["v"]
            except tomllib.TOMLDecodeError:
                opts[key] = value
        spec = head.strip()
    return load_method(spec), opts


def load_method(spec: str) -> type:
    """The class ``module:Class`` names, checked against the protocol.

    Raises
    ------
    ValueError
        A malformed spec, a module or class that does not exist, or a class without
        the protocol's methods.
    """
    if spec.count(":") != 1 or not all(spec.split(":")):
        raise ValueError(f"--online {spec!r}: expected module:Class")
    mod, name = spec.split(":")
    try:
        module = importlib.import_module(mod)
    except ImportError as exc:
        raise ValueError(f"--online {spec!r}: cannot import {mod} ({exc})") from None
    cls = getattr(module, name, None)
    if cls is None:
        raise ValueError(f"--online {spec!r}: {mod} has no {name}")
    check_online_method(cls, spec)
    return cls


class _Run:
    """One method instance driven over one stream by one operator."""

    def __init__(self, cls: type, options: Mapping[str, Any], name: str, warmup: int) -> None:
        self.cls, self.options, self.name, self.warmup = cls, dict(options), name, warmup

    def replay(
        self,
        missions: Sequence[np.ndarray],
        label: np.ndarray,
        channels: Sequence[str],
        units: Sequence[str],
        rate_hz: float,
        operator: Mapping[str, Any],
        seed: int,
        where: str,
        schedule: np.ndarray | None = None,
        slot: Slot | None = None,
    ) -> tuple[np.ndarray, np.ndarray, int]:
        """Scores (T,), the asked mask (T,) and the number of answers delivered.

        With a ``slot`` (:mod:`~faultbed.detector.evaluation.online_checkpoints`), a
        finished replay is read back, one cut at a seam goes on from there, and the
        replay is kept as it goes.
        """
        if slot is not None and (kept := slot.done()) is not None:
            return kept
        m = self._build()
        # Scheduled questions are all answered, as faultbed run's random feedback is: the
        # operator holds as many as the schedule asks (each still answered late).
        pending = max(1, int(schedule.sum())) if schedule is not None else 1
        op = make_operator(**operator, sample_rate_hz=rate_hz, seed=seed, max_pending=pending)
        n = int(sum(len(x) for x in missions))
        score = np.full(n, np.nan)
        asked = np.zeros(n, dtype=bool)
        delivered = 0
        k = 0
        first = 0
        resumable = can_resume(m)
        if slot is not None and resumable and (cut := slot.part()) is not None:
            state, arrays, meta = cut
            try:
                m.load_state_dict(state)
            except Exception as exc:  # a user's method failing: one line
                raise ValueError(
                    f"online method {self.name}: load_state_dict() raised on the checkpoint "
                    f"{slot.part_path} ({type(exc).__name__}: {exc})"
                ) from None
            op.set_state(meta["operator"])
            score[:], asked[:] = arrays["score"], arrays["asked"]
            k, first, delivered = int(meta["step"]), int(meta["mission"]), int(meta["delivered"])

        def call(fn: Callable[..., Any], *args: Any) -> Any:
            try:
                return fn(*args)
            except Exception as exc:  # a user's method failing: one line naming the step
                raise ValueError(
                    f"online method {self.name}: {fn.__name__}() raised at step {k} of "
                    f"{where} ({type(exc).__name__}: {exc})"
                ) from None

        on_question = getattr(m, "on_question", None)
        for j in range(first, len(missions)):
            x = missions[j]
            if slot is not None and resumable and j > first and slot.due():
                state = method_state(call(m.state_dict), self.name)
                meta = {"step": k, "mission": j, "delivered": delivered,
                        "operator": op.get_state()}  # fmt: skip
                slot.save_part(state, {"score": score, "asked": asked}, meta)
            call(m.reset, list(channels), list(units), float(rate_hz))
            for i in range(len(x)):
                for a in op.due(k):
                    call(m.learn_one, a.query_step, int(a.value))
                    delivered += 1
                s = call(m.score_one, x[i].copy())
                try:
                    s = float(s)
                except (TypeError, ValueError):
                    raise ValueError(
                        f"online method {self.name}: score_one() at step {k} of {where} "
                        f"returned {type(s).__name__}, not one number"
                    ) from None
                if not math.isfinite(s) and i >= self.warmup - 1:
                    raise ValueError(
                        f"online method {self.name}: score_one() is {s} at step {k} of "
                        f"{where} (only a mission's first warmup - 1 = {self.warmup - 1} "
                        "steps may be NaN)"
                    )
                score[k] = s
                want = bool(schedule[k]) if schedule is not None else bool(call(m.wants_label))
                if want and op.accepts():
                    asked[k] = True
                    if on_question is not None:
                        call(on_question, k)
                    a = op.query(k, float(label[k]))
                    if a is not None:
                        call(m.learn_one, a.query_step, int(a.value))
                        delivered += 1
                k += 1
        if slot is not None:
            slot.save_done(score, asked, delivered)
        return score, asked, delivered

    def _build(self) -> Any:
        try:
            return self.cls(**self.options)
        except Exception as exc:  # a user's constructor failing: one line
            raise ValueError(
                f"online method {self.name}: cannot be built ({type(exc).__name__}: {exc})"
            ) from None

    @classmethod
    def probed(cls, method: type, options: Mapping[str, Any], label: str) -> _Run:
        """A run whose name and warm-up are read from one instance (a Student's window
        is set per instance): its own ``name`` if it has one, else ``label``."""
        run = cls(method, options, label, 1)
        probe = run._build()
        own = getattr(probe, "name", None)
        run.name = own if isinstance(own, str) and own else label
        run.warmup = max(1, int(getattr(probe, "warmup", 1)))
        return run


def check_resumable(
    cls: type,
    options: Mapping[str, Any] | None = None,
    *,
    missions: Sequence[np.ndarray] | None = None,
    label: np.ndarray | None = None,
    channels: Sequence[str] | None = None,
    operator: str = "late",
    delay_s: float = 2.0,
    rate_hz: float = 50.0,
    seed: int = 0,
) -> None:
    """ValueError unless ``cls`` resumed from a checkpoint goes on as if never cut.

    The contract check of the protocol's ``state_dict`` / ``load_state_dict``: the
    missions are replayed once straight, then again stopped right after the checkpoint
    at the second mission's seam and resumed from it in a fresh instance. The scores,
    the questions and the answers must be equal bit for bit.

    Parameters
    ----------
    cls, options
        The method and its constructor options.
    missions, label, channels
        At least two ``(T_i, C)`` missions, the stream's labels (answers' values) and
        the channel names; by default three seeded random-walk missions of four
        channels, with a fault in the middle one.
    operator, delay_s, rate_hz, seed
        The simulated operator, as in :func:`evaluate_online`.

    Examples
    --------
    >>> class Counter:
    ...     def __init__(self): self.n = 0
    ...     def reset(self, channels, units, rate_hz): pass
    ...     def score_one(self, x): self.n += 1; return float(self.n % 7)
    ...     def wants_label(self): return self.n % 50 == 0
    ...     def learn_one(self, step, y): self.n += 3 * y
    ...     def state_dict(self): return {"n": self.n}
    ...     def load_state_dict(self, state): self.n = int(state["n"])
    >>> check_resumable(Counter)
    >>> class Forgetful(Counter):
    ...     def load_state_dict(self, state): pass
    >>> check_resumable(Forgetful)
    Traceback (most recent call last):
    ...
    ValueError: online method Forgetful: resumed from its checkpoint at step 300, its ...
    """
    import tempfile

    from faultbed.detector.evaluation.online_checkpoints import Halted

    name = getattr(cls, "__name__", repr(cls))
    check_online_method(cls, name)
    if not can_resume(cls):
        raise ValueError(f"online method {name}: has no state_dict() / load_state_dict()")
    if missions is None:
        rng = np.random.default_rng(seed)
        missions = [np.cumsum(rng.normal(size=(300, 4)), axis=0) for _ in range(3)]
        label = np.zeros(900)
        label[400:500] = 1.0
        channels = [f"c{i}" for i in range(4)]
    if len(missions) < 2:
        raise ValueError("check_resumable: needs at least two missions (a seam to cut at)")
    n = sum(len(x) for x in missions)
    label = np.zeros(n) if label is None else np.asarray(label, dtype=np.float64)
    channels = (
        list(channels) if channels is not None else [f"c{i}" for i in range(missions[0].shape[1])]
    )
    units = [""] * len(channels)
    op = {"name": operator, "delay_s": delay_s, "flip_prob": 0.0, "budget": None}
    run = _Run.probed(cls, dict(options or {}), name)
    args = (missions, label, channels, units, rate_hz, op, seed, "the check's stream")
    straight = run.replay(*args)
    with tempfile.TemporaryDirectory() as d:
        folder = CheckpointFolder(d + "/c", {"check": name}, every_s=0.0)
        cut = folder.slot(0, name, "stream")
        cut.halt = True
        try:
            run.replay(*args, slot=cut)
        except Halted:
            pass
        at = int(cut.part()[2]["step"])
        again = run.replay(*args, slot=folder.slot(0, name, "stream"))
    for what, a, b in (("scores", straight[0], again[0]), ("questions", straight[1], again[1])):
        if not np.array_equal(a, b, equal_nan=True):
            diff = a != b
            if a.dtype.kind == "f":
                diff &= ~(np.isnan(a) & np.isnan(b))
            bad = int(np.flatnonzero(diff)[0])
            raise ValueError(
                f"online method {name}: resumed from its checkpoint at step {at}, its "
                f"{what} differ from an uninterrupted run's from step {bad}"
            )
    if straight[2] != again[2]:
        raise ValueError(
            f"online method {name}: resumed from its checkpoint at step {at}, it received "
            f"{again[2]} answers, an uninterrupted run {straight[2]}"
        )


def _occurrences(st: SeedStream, rate: float) -> list[Occurrence]:
    windows = st.fault_windows or [[] for _ in st.missions]
    return occurrences(windows, [sp.start for sp in st.missions], rate)


def _lifelong(occ, st, sc, f, a, tw, ta, thr, rate) -> dict[str, Any]:
    starts = [sp.start for sp in st.missions]
    return lifelong_metrics(occ, st.label, sc, starts, f, a, tw, ta, thr, rate, st.window)


class OnlineLeaderboard(Leaderboard):
    """The leaderboard of online methods: ``faultbed eval``'s, with the questions."""

    def markdown(self) -> str:
        """The table (mean and 95 % interval over test seeds)."""
        n = self.info.get("n_seeds", 0)
        op = self.info.get("operator", {})
        out = [
            f"# Online leaderboard: {self.dataset}",
            "",
            f"{n} test seeds; mean [95 % interval]. Operator: {_operator_words(op)}, one "
            "question at a time. *random at equal answers*: the same method asking at "
            "random steps, as many as it had answers. Question lift: share of questions in "
            "fault windows over the anomaly ratio (random questions have 1). Alarms at "
            f"the {ALARM_QUANTILE:.1%} quantile of the validation split's fault-free scores.",
            "",
            "| rank | method | VUS-PR | twin VUS-PR | above twin | asked | answered | dropped "
            "| asked on twins | question lift | onsets covered | delay (s) | false alarms / h |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        ranked = [r for r in self.rows if not r.get("constant")]
        ref = [r for r in self.rows if r.get("constant")]
        for i, r in enumerate([*ranked, *ref], 1):
            name = r["name"].replace("|", "\\|")
            rank, name = (i, name) if not r.get("constant") else ("ref", f"*{name}*")
            out.append(
                f"| {rank} | {name} | {_ci(r['vus_pr'])} | {_ci(r['twin_vus_pr'])} | "
                f"{r['above_twin']['verdict']} | {_ci(r['asked'], 1)} | "
                f"{_ci(r['answered'], 1)} | {_ci(r.get('dropped'), 1)} | "
                f"{_ci(r['twin_asked'], 1)} | "
                f"{_ci(r['question_lift'], 2)} | {_ci(r['onset_coverage'], 2)} | "
                f"{_ci(r['delay_s'], 1)} | {_ci(r['false_alarms_per_h'], 1)} |"
            )
        if any("lifelong" in r for r in self.rows):
            out += _lifelong_table(self.rows)
        return "\n".join(out) + "\n"

    def write(self, out: str | Path) -> dict[str, Path]:
        """The leaderboard's files, and ``lifelong.png`` when it has lifelong figures."""
        paths = super().write(out)
        if any("lifelong" in r for r in self.rows):
            paths["lifelong"] = Path(out) / "lifelong.png"
            _lifelong_figure(self, paths["lifelong"])
        return paths


def _lifelong_table(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    out = [
        "",
        "## Lifelong",
        "",
        "Per occurrence of a fault kind: recall (share of its scored steps at or above "
        "the alarm threshold) at the kind's 1st, 2nd and 3rd occurrence. Forgetting "
        "drop: recall over the rest of the occurrence in which the kind was first "
        "answered, minus recall at its next occurrence (positive: forgotten). Per hour "
        "of stream: questions, and alarm onsets on the twins (same drift, no fault), in "
        "the first and the last hour. docs/lifelong.md says how each is computed.",
        "",
        "| method | recall 1st | 2nd | 3rd | forgetting drop | questions / h, first "
        "hour | last hour | twin false alarms / h, first hour | last hour |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        ll = r.get("lifelong")
        if not ll:
            continue
        name = r["name"].replace("|", "\\|")
        cells = [_ci(ll[k], 2) for k in ("recall_1st", "recall_2nd", "recall_3rd")]
        cells.append(_ci(ll["forgetting_drop"], 2))
        cells += [
            _ci(ll[k], 1)
            for k in ("asked_first_h", "asked_last_h", "twin_alarms_first_h", "twin_alarms_last_h")
        ]
        out.append(f"| {name} | " + " | ".join(cells) + " |")
    return out


def _lifelong_figure(board: OnlineLeaderboard, path: Path) -> None:
    """The first test stream at hour scale: each minute's largest score over the alarm
    threshold (faulty and twins), recall per occurrence, questions per hour and twin
    false alarms per hour, one line per method, the faults shaded."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from faultbed.files import write_bytes

    rows = [r for r in board.rows if r.get("lifelong")]
    occ = board.info.get("lifelong", {}).get("occurrences", [[]])[0]
    rate = float(board.info.get("rate_hz", 50.0))
    hours_total = float(board.info.get("lifelong", {}).get("hours", [1.0])[0])
    fig, axes = plt.subplots(4, 1, figsize=(10, 10), sharex=True)
    for r in rows:
        first = r["lifelong"]["streams"][0]
        thr = float(r["threshold"]) if r.get("threshold") else 1.0
        per_min = np.asarray(first["score_max_per_min"], dtype=float)
        minutes = (np.arange(per_min.size) + 0.5) / 60.0
        (line,) = axes[0].plot(minutes, per_min / thr, lw=0.8, label=r["name"])
        twin = np.asarray(first["twin_score_max_per_min"], dtype=float) / thr
        axes[0].plot(minutes, twin, lw=0.6, ls=":", color=line.get_color())
        t = [o["start"] / rate / 3600.0 for o in first["occurrences"]]
        axes[1].plot(t, [o["recall"] for o in first["occurrences"]], "o-", ms=3)
        # per hour: a point at each hour's middle (of the part the stream covers), joined
        starts = np.arange(len(first["asked_per_h"]), dtype=float)
        hours = (starts + np.minimum(starts + 1.0, hours_total)) / 2.0
        axes[2].plot(hours, first["asked_per_h"], "o-", ms=3)
        axes[3].plot(hours, first["twin_alarms_per_h"], "o-", ms=3)
    for o in occ:
        a, b = o["start"] / rate / 3600.0, o["end"] / rate / 3600.0
        for ax in axes[:2]:
            ax.axvspan(a, max(b, a + 0.005), color="0.88", lw=0, zorder=0)
        axes[1].text(a, 1.02, o["kind"].split("_")[0][:6], rotation=90, fontsize=6, va="bottom")
    axes[0].axhline(1.0, color="k", lw=0.6)
    axes[0].set_xlim(0.0, max(hours_total, 1e-3))
    axes[0].set(ylabel="largest score per minute\n/ alarm threshold", yscale="log")
    axes[1].set(ylabel="recall per occurrence", ylim=(0, 1))
    axes[2].set(ylabel="questions / h (per hour)", ylim=(0, None))
    axes[3].set(
        ylabel="twin false alarms / h\n(per hour)", xlabel="stream time (h)", ylim=(0, None)
    )
    axes[0].legend(fontsize=7, loc="upper left")
    axes[0].set_title(
        "first test stream: faulty (solid), twins (dotted), faults shaded", fontsize=9
    )
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    write_bytes(path, buf.getvalue())


def _operator_words(op: Mapping[str, Any]) -> str:
    kind = op.get("kind")
    if kind == "late":
        words = f"late ({op.get('delay_s', 0):g} s)"
    elif kind == "noisy":
        words = f"noisy (flip probability {op.get('flip_prob', 0):g})"
    else:
        words = str(kind)
    return words + (f", at most {op['budget']} answers" if op.get("budget") is not None else "")


def _options_name(cls: type, options: Mapping[str, Any]) -> str:
    base = getattr(cls, "name", None)
    base = base if isinstance(base, str) and base else cls.__name__
    return base + (f" ({', '.join(f'{k}={v}' for k, v in options.items())})" if options else "")


def evaluate_online(
    dataset: str | Any,
    methods: Sequence[type | str | tuple[type | str, Mapping[str, Any]]],
    *,
    operator: str = "late",
    delay_s: float = 2.0,
    flip_prob: float = 0.0,
    budget: int | None = None,
    random_rows: bool = True,
    out: str | None = None,
    say: Callable[[str], None] | None = None,
    seed: int = 0,
    lifelong: bool | None = None,
    checkpoint: str | Path | None = None,
    resume: bool = False,
    checkpoint_every_s: float = 60.0,
) -> OnlineLeaderboard:
    """Replay every online method on ``dataset``'s test split; the leaderboard.

    Parameters
    ----------
    dataset : path or Dataset
        A folder written by ``faultbed dataset build``.
    methods : sequence
        Classes of the online protocol (module notes), ``"module:Class"`` strings, or
        ``(class, options)`` pairs; each run builds ``cls(**options)``.
    operator, delay_s, flip_prob, budget
        The simulated operator (:func:`~faultbed.detector.online.operators.make_operator`).
    random_rows : bool
        Also run each method with random questions at its own number of answers.
    out : path, optional
        Where ``leaderboard.md`` / ``.json`` / ``.png`` go.
    seed : int
        Seeds the operators' flips and the random questions.
    lifelong : bool, optional
        Add the lifelong figures (:mod:`~faultbed.detector.evaluation.lifelong`) to
        every row; by default when a test stream lasts an hour or more.
    checkpoint : path, optional
        Keep every replay in this folder as it goes
        (:mod:`~faultbed.detector.evaluation.online_checkpoints`), and remove it once the
        leaderboard is written; the command line's is ``<out>/checkpoints``.
    resume : bool
        Go on from the checkpoints an interrupted evaluation left in ``checkpoint``.
    checkpoint_every_s : float
        Seconds between two mission-seam checkpoints of one replay (methods with
        ``state_dict`` / ``load_state_dict``).

    Raises
    ------
    ValueError, OSError
        A bad dataset, method or operator; a method that misbehaves (module notes).
    """
    from faultbed.scenarios.recording import Recording

    say = say or (lambda s: None)
    ds = dataset if isinstance(dataset, Dataset) else load_dataset(dataset)
    specs: list[tuple[type, dict[str, Any]]] = []
    for m in methods:
        cls, opts = m if isinstance(m, tuple) else (m, {})
        if isinstance(cls, str):
            cls, given = parse_method(cls)
            opts = {**given, **opts}
        check_online_method(cls, getattr(cls, "__name__", repr(cls)))
        specs.append((cls, dict(opts)))
    if not specs:
        raise ValueError("eval: no online method given (--online)")
    op_kw = {"name": operator, "delay_s": delay_s, "flip_prob": flip_prob, "budget": budget}
    make_operator(**op_kw)  # refuses a bad operator before anything runs
    # a suite's shifted test groups (`condition`) are offline eval's axis, not streamed
    test_e = ds.split("test", twins=False, shifted=False)
    val_e = [e for e in ds.split("validation") if e["label"]["fault_steps"] == 0]
    if not test_e:
        raise ValueError(f"{ds.root}: the dataset has no (unshifted) test recordings")
    if not val_e:
        raise ValueError(f"{ds.root}: no fault-free validation recording for the thresholds")
    by_file = {e["file"]: e for e in ds.entries}
    seeds = sorted({e["seed"] for e in test_e})
    streams, first = [], None
    for s in seeds:
        fe = [e for e in test_e if e["seed"] == s]
        te = [by_file[e["twin_file"]] if e["twin_file"] else e for e in fe]
        faulty = [Recording.read(ds.path(e)) for e in fe]
        twins = [Recording.read(ds.path(e)) for e in te]
        first = first or faulty[0]
        names = [e["mission"] or e["scenario"] for e in fe]
        streams.append(
            (s, SeedStream.from_recordings(faulty, twins, names, [e["faults"] for e in fe]))
        )
    val = [Recording.read(ds.path(e)).data for e in val_e]
    if resume and checkpoint is None:
        raise ValueError("--resume needs the checkpoint folder of the evaluation to continue")
    channels = list(first.channels)
    from faultbed.sim.channels import CHANNELS

    unit_of = {c.name: c.unit for c in CHANNELS}
    units = [unit_of.get(c, "") for c in channels]
    rate = float(first.sample_rate_hz)
    delay_steps = round(delay_s * rate) if operator == "late" else 0
    if lifelong is None:
        lifelong = any(st.n_steps >= LIFELONG_FROM_H * 3600 * rate for _, st in streams)
    occ = [_occurrences(st, rate) for _, st in streams] if lifelong else []

    runs = [_Run.probed(cls, opts, _options_name(cls, opts)) for cls, opts in specs]
    names = [r.name for r in runs]
    for nm in names:
        if names.count(nm) > 1:
            raise ValueError(f"eval: two online methods are both named {nm!r}; give them names")
    # The same scored steps for every row, the constant score's included (as in eval).
    warm = max(r.warmup for r in runs)
    rows: list[dict[str, Any]] = []
    store = None
    if checkpoint is not None:  # made last: nothing before the replays may fail past it
        used = [*test_e, *(by_file[e["twin_file"]] for e in test_e if e["twin_file"]), *val_e]
        fingerprint = {
            "recordings": sorted([e["file"], e["sha256"]] for e in used),
            "methods": [
                [f"{c.__module__}:{c.__qualname__}", o, source_sha256(c)] for c, o in specs
            ],
            "operator": op_kw,
            "seed": seed,
        }
        store = CheckpointFolder(checkpoint, fingerprint, resume=resume, every_s=checkpoint_every_s)
        say(f"checkpoints in {store.root} (--resume continues an interrupted evaluation)")
    # A method's error is no interruption: resuming it would replay kept results of
    # the code that failed, so its checkpoints go with the error.
    with store.held(discard_on=ValueError) if store is not None else contextlib.nullcontext():
        for row_i, run in enumerate(runs):
            name = run.name

            def slot(where: str, row_i: int = row_i, name: str = name) -> Slot | None:
                return store.slot(row_i, name, where) if store is not None else None

            t0 = time.perf_counter()
            vs, _, _ = run.replay(
                val, np.zeros(sum(len(v) for v in val)), channels, units, rate, op_kw, seed,
                "the validation recordings", slot=slot("the validation recordings"),
            )  # fmt: skip
            starts = np.cumsum([0, *[len(v) for v in val[:-1]]])
            keep = np.concatenate(
                [
                    np.arange(a + run.warmup - 1, a + len(v))
                    for a, v in zip(starts, val, strict=True)
                ]
            )
            thr = float(np.quantile(vs[keep], ALARM_QUANTILE))
            own, rnd, own_ll, rnd_ll = [], [], [], []
            delivered_on: list[int] = []
            for i, (s, st) in enumerate(streams):
                sc = st.scored(warm)
                where = f"test seed {s}"
                f, a, got = run.replay(
                    st.faulty, st.label, channels, units, rate, op_kw, seed + i, where,
                    slot=slot(where),
                )  # fmt: skip
                tw, ta, _ = run.replay(
                    st.twin, np.zeros_like(st.label), channels, units, rate, op_kw, seed + i,
                    f"test seed {s} (twins)", slot=slot(f"test seed {s} (twins)"),
                )  # fmt: skip
                own.append(method_metrics(st, sc, f, tw, asked=a, answered=got, twin_asked=ta,
                                          threshold=thr))  # fmt: skip
                delivered_on.append(got)
                if lifelong:
                    own_ll.append(_lifelong(occ[i], st, sc, f, a, tw, ta, thr, rate))
            # A method that never asks has no random row; one that asks on some seeds has
            # one on every seed (none asked on the others), so its seeds pair up.
            asks = any(m["asked"] for m in own)
            for i, (s, st) in enumerate(streams if random_rows and asks else []):
                sc = st.scored(warm)
                where = f"test seed {s}"
                n_sc = int(sc.sum())
                # as many questions as the method had answers (one asked too late to be
                # answered is dropped): random's are all answered
                p = float(delivered_on[i]) / n_sc if n_sc else 0.0
                mask = np.zeros(st.n_steps, dtype=bool)
                mask[sc] = random_schedule(sc, p, delay_steps, seed=[seed, i])
                rf, ra, rgot = run.replay(
                    st.faulty, st.label, channels, units, rate, op_kw, seed + i,
                    where + " (random questions)", schedule=mask,
                    slot=slot(where + " (random questions)"),
                )  # fmt: skip
                rt, rta, _ = run.replay(
                    st.twin, np.zeros_like(st.label), channels, units, rate, op_kw, seed + i,
                    where + " (random questions, twins)", schedule=mask,
                    slot=slot(where + " (random questions, twins)"),
                )  # fmt: skip
                rnd.append(method_metrics(st, sc, rf, rt, asked=ra, answered=rgot, twin_asked=rta,
                                          threshold=thr))  # fmt: skip
                if lifelong:
                    rnd_ll.append(_lifelong(occ[i], st, sc, rf, ra, rt, rta, thr, rate))
            say(f"{name}: {len(streams)} seed(s) in {time.perf_counter() - t0:.1f} s")
            for label, ps, ll in (
                (name, own, own_ll),
                (f"{name}, random at equal answers", rnd, rnd_ll),
            ):
                if not ps:
                    continue
                row = {"name": label, "threshold": thr, "causal": True, "causal_check": "online"}
                row.update(_aggregate(ps, [st for _, st in streams], seeds))
                for fld in _QUESTION_FIELDS:
                    row[fld] = figure_ci(fld, [float(m.get(fld, float("nan"))) for m in ps])
                if ll:
                    row["lifelong"] = {**summarise_lifelong(ll), "streams": ll}
                rows.append(row)
    # the constant score: the chance level (no questions)
    const = []
    for _, st in streams:
        z = np.zeros(st.n_steps)
        const.append(method_metrics(st, st.scored(warm), z, z, threshold=None))
    row = {"name": "Constant score", "constant": True, "causal": True, "causal_check": "online"}
    row.update(_aggregate(const, [st for _, st in streams], seeds))
    for fld in _QUESTION_FIELDS:
        row[fld] = figure_ci(fld, [float("nan")] * len(const))
    rows.append(row)
    rows.sort(key=lambda r: (bool(r.get("constant")), -np.nan_to_num(r["vus_pr"]["mean"], nan=-1)))
    info = {
        "n_seeds": len(seeds),
        "test_seeds": seeds,
        "scored_from_step": warm,
        "operator": {
            "kind": operator,
            "delay_s": delay_s,
            "flip_prob": flip_prob,
            "budget": budget,
        },
        "alarm_quantile": ALARM_QUANTILE,
        "protocol": "online (docs/benchmark-your-online-method.md)",
    }
    info["rate_hz"] = rate
    if lifelong:
        info["lifelong"] = {
            "hours": [st.n_steps / rate / 3600.0 for _, st in streams],
            "occurrences": [[o.to_dict() for o in oc] for oc in occ],
        }
    board = OnlineLeaderboard(ds.info.get("suite", {}).get("name") or ds.root.name, rows, info)
    if out is not None:
        board.write(out)
    if store is not None:
        store.remove()
    return board
