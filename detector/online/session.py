"""The session of ``faultbed online``: recordings replayed through the online Student,
resumably (fingerprint, answer journal, checkpoints, resume, final metrics).

The recordings are replayed one after another as one stream, each recording a
mission, by the evaluation's rule (:func:`faultbed.detector.evaluation.streams.scored_steps`):
the head's learning carries from one mission to the next, but every mission starts
its window afresh (:meth:`OnlineDetector.new_mission`), so its first L - 1 steps have
no score, are never asked about and are left out of the final VUS-PR. The simulated
operator stays outside the detector: this loop asks it and feeds its answers back
(:func:`faultbed.detector.online.replay.step_with_operator`). Written into ``--out``:

- ``scores.parquet``: one row per step: ``step``, ``t`` (the mission's own time),
  ``mission`` (the recording's file stem), ``score``, ``uncertainty``, ``asked``,
  ``answer`` (the answer to that step's question, NaN if none), ``label``, ``alarm``
  (the score at or above the alarm threshold: ``--threshold``, or the 99.9 % quantile
  of the Student's score on the ``--calibration`` recordings, ``faultbed run``'s rule;
  null without either), ``hint`` (at an asked step and at each alarm's first step, the
  channels that drive the Student's score there with their shares,
  :mod:`faultbed.detector.online.hints`; null elsewhere; the first few of each are
  printed too, and all are kept in the answer journal's ``hints`` table);
- ``summary.json``: final VUS-PR (TSB-AD's rule; the window from the stream's first
  channel), VUS-PR of a constant score beside it, interventions, answers, refusals,
  the options, and a SHA-256 of the final head;
- ``checkpoint.npz`` (every ``--checkpoint-every`` steps and at the end) and
  ``answers.sqlite`` (every answer, written before it is applied): see
  :mod:`faultbed.detector.online.journal`; ``steps.bin``, the per-step results so far
  (fixed-size records, fsync'ed before each checkpoint, truncated to the checkpoint
  on resume: :class:`faultbed.detector.online.steplog.StepLog`). ``--resume``
  continues from the checkpoint and takes the answers it meets again from the
  journal; the result is the same, bit for bit, as a run that was never interrupted
  (with the same ``--checkpoint-every``).

By default every sample goes through
:meth:`faultbed.detector.online.detector.OnlineDetector.step`, as on the robot.
``--fast`` replays each checkpoint interval (cut at mission starts) in one batch
(:func:`faultbed.detector.online.replay.replay_samples`): the same questions, answers
and final head, scores equal to rounding, several times faster with a large Student;
a fast run resumes only as a fast run (the option is part of the run's identity).

Memory does not grow with the stream: recordings are read one column at a time into
a scratch file and back in row blocks (:class:`RecordingStream`), results go to
``steps.bin`` as they are made, and ``scores.parquet`` is written from it in row
groups of :data:`SCORE_ROWS`. Only the final VUS-PR holds stream-long arrays: the
label and score of the scored steps (9 bytes a step, read from ``steps.bin``), after
the detector has been freed. See docs/command-line.md, "Long online runs".

The threshold of ``--strategy uncertainty``: the uncertainty has no unit shared across
Students, so ``--calibration REC...`` sets it by the rule of ``faultbed run``
(``--tau-scale`` x the ``--tau-quantile``-quantile of the Student's uncertainty on those
held-out nominal recordings); ``--tau`` gives an explicit value instead. One of the two
is required, for every strategy of :data:`TAU_STRATEGIES`. The score margin's alarm
threshold is ``--threshold``, or the 99.9 % quantile of the Student's score on the
``--calibration`` recordings (``faultbed run``'s rule); its margin starts at a tenth
of the threshold's size.

Safety around the run: every input is checked before ``--out`` is created (a refused
call leaves nothing); an exclusive ``flock`` on ``--out/.faultbed-online.lock`` is held
for the life of the run (the kernel drops it on any exit, ``kill -9`` included), so a
second process on the same folder is refused with one line; with the lock held, the
temporary files of writes cut by a kill are stale and removed. BLAS runs on one thread
(recorded in the fingerprint), so a resume under another ``OPENBLAS_NUM_THREADS`` is
still bit-exact. SIGTERM stops the run like Ctrl-C (exit 143 and 130): the last
checkpoint and the journal stay, ready for ``--resume``.
"""

from __future__ import annotations

import hashlib
import itertools
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from faultbed.detector.console import echo, progress_bar
from faultbed.detector.evaluation.streams import READ_ROWS, RecordingStream
from faultbed.detector.online.steplog import STEP_RECORD, StepLog

from faultbed.files import FolderLock, ensure_writable_dir
from faultbed.memory import give_back_arrow_memory, give_back_freed_memory

CHECKPOINT = "checkpoint.npz"
JOURNAL = "answers.sqlite"
SCORES = "scores.parquet"
SUMMARY = "summary.json"
STEPS = "steps.bin"


#: Longest late-operator delay accepted (one day; more is a typo, not an operator).
MAX_DELAY_S = 86_400.0
#: Variable uncertainty counts its spending over this many seconds of scored steps.
VARIABLE_WINDOW_S = 60.0
#: The strategies whose threshold is a tau (or starts at one): --calibration or --tau.
TAU_STRATEGIES = ("uncertainty", "variable", "randomized_variable", "split", "novelty")
#: The lock file that marks a folder in use by a live run (see faultbed.files.FolderLock).
LOCK = ".faultbed-online.lock"


def check_options(options: dict[str, Any], calibration: list[Path]) -> None:
    """Refuse bad option values before anything is read or created.

    Raises
    ------
    ValueError
        Naming the option and the accepted range.
    """

    def number(flag: str, key: str, lo: float, hi: float, *, open_lo: bool = False) -> None:
        v = options[key]
        ok = isinstance(v, int | float) and not isinstance(v, bool) and np.isfinite(v)
        ok = ok and v <= hi and (v > lo if open_lo else v >= lo)
        if not ok:
            rng = f"({lo:g}, {hi:g}]" if open_lo else f"[{lo:g}, {hi:g}]"
            raise ValueError(f"{flag}: expected a number in {rng}, got {v!r}")

    from faultbed.detector.online.strategies import STRATEGIES

    try:
        STRATEGIES.resolve(options["strategy"])
    except ValueError as exc:
        raise ValueError(f"--strategy: {exc}") from None
    number("--p", "p", 0.0, 1.0)
    number("--flip-prob", "flip_prob", 0.0, 1.0)
    number("--delay", "delay_s", 0.0, MAX_DELAY_S)
    number("--tau-quantile", "tau_quantile", 0.0, 1.0)
    number("--tau-scale", "tau_scale", 0.0, 1e12, open_lo=True)
    if options["tau"] is not None:
        number("--tau", "tau", 0.0, 1e300)
        if calibration:
            raise ValueError("--tau and --calibration: give one of them, not both")
    elif options["strategy"] in TAU_STRATEGIES and not calibration:
        raise ValueError(
            f"--strategy {options['strategy']} needs a threshold: --calibration REC "
            "(held-out nominal recordings; tau = --tau-scale x the --tau-quantile-quantile "
            "of the Student's uncertainty on them) or an explicit --tau"
        )
    if options.get("threshold") is not None:
        number("--threshold", "threshold", -1e300, 1e300)
    elif options["strategy"] == "margin" and not calibration:
        raise ValueError(
            "--strategy margin needs the Student's alarm threshold: --calibration REC (the "
            "99.9 % quantile of its score on them, as faultbed run sets it) or --threshold"
        )
    for flag, key, lo, hi, open_lo in (
        ("--ratio", "ratio", 0.0, 1e12, True),
        ("--half-life", "half_life_s", 0.0, MAX_DELAY_S, True),
        ("--share", "share", 0.0, 1.0, True),
    ):
        if key in options:
            number(flag, key, lo, hi, open_lo=open_lo)


def _sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
    except OSError as exc:
        raise OSError(f"{path}: cannot read ({exc.strerror or exc})") from None
    return h.hexdigest()


def head_digest(head: Any) -> str:
    """SHA-256 over the head's arrays (to compare final states bit for bit)."""
    h = hashlib.sha256()
    for name, a in sorted(head.to_arrays(prefix="", copy=False).items()):
        h.update(name.encode())
        # P a block of rows at a time: no second k x k array (8 k^2 bytes).
        for block in a.row_blocks() if hasattr(a, "row_blocks") else [a]:
            h.update(np.ascontiguousarray(block).reshape(-1).view(np.uint8))
    return h.hexdigest()


def calibrated_tau(
    student: Any, paths: list[Path], scale: float, quantile: float
) -> tuple[float, float]:
    """``scale`` x the ``quantile``-quantile of the Student's uncertainty on ``paths``.

    The rule of ``faultbed run`` (see :mod:`faultbed.detector.pipeline.config`): the
    uncertainty has no unit shared across Students, so tau is set from the Student's
    own uncertainty on held-out nominal recordings. Returns ``(tau, quantile value)``.

    Raises
    ------
    ValueError
        When the recordings lack a Student channel or hold no full window.
    """
    ref = float(np.quantile(_along(student, paths, score=False), quantile))
    return scale * ref, ref


def calibrated_threshold(student: Any, paths: list[Path]) -> float:
    """The Student's alarm threshold on ``paths``: the ``ALARM_QUANTILE``-quantile of
    its score, the rule of ``faultbed run``'s calibration (the score margin's)."""
    from faultbed.detector.evaluation.protocol import ALARM_QUANTILE

    return float(np.quantile(_along(student, paths, score=True), ALARM_QUANTILE))


def _along(student: Any, paths: list[Path], *, score: bool) -> np.ndarray:
    from faultbed.detector.evaluation.protocol import UNCERTAINTY_ROWS, uncertainty_along

    # Each recording starts its windows afresh, as the pipeline's calibration does, and
    # is read in the blocks the pipeline cuts its series into (the same values, bit for
    # bit), so a long calibration recording is never held whole.
    parts = [np.zeros(0)]
    for path in paths:
        one = RecordingStream([path], tuple(student.channels))
        blocks = (b["data"] for b in one.batches(0, UNCERTAINTY_ROWS))
        parts.append(uncertainty_along(student, blocks, score=score))
    u = np.concatenate(parts)
    if u.size == 0:
        raise ValueError(
            f"--calibration: the recordings hold no full window of {student.config.window} "
            "finite samples"
        )
    return u


def run_online(
    student_file: Path,
    recordings: list[Path],
    out: Path,
    options: dict[str, Any],
    *,
    resume: bool = False,
    quiet: bool = True,
    calibration: list[Path] | None = None,
    on_checkpoint: Callable[[int], None] | None = None,
    on_loop_end: Callable[[], None] | None = None,
    explain_dir: Path | None = None,
) -> dict[str, Any]:
    """The body of ``faultbed online`` (see the module docstring); returns the summary.

    ``explain_dir``, optional: a folder that gets one figure per question
    (``question-<step>.png``: its top channels over the last seconds against their
    nominal band, :func:`faultbed.detector.online.hints.question_hint_texts`); not part
    of the run's identity.

    ``on_checkpoint(step)`` is called before each checkpoint is written, and
    ``on_loop_end()`` once the loop is over and the detector freed, before the final
    stages (the benchmark measures memory there; nothing else needs them).

    Everything is checked (options, Student, recordings, calibration, operator) before
    anything is created; the folder is then locked for the life of the run
    (:class:`faultbed.files.FolderLock`). A run that fails before its first step
    removes what it created. BLAS is pinned to one thread, so that a resume under
    another ``OPENBLAS_NUM_THREADS`` continues bit for bit.
    """
    from threadpoolctl import threadpool_limits

    calibration = [Path(c) for c in calibration or []]
    options = dict(options)
    options.setdefault("tau_scale", 1.0)
    options.setdefault("tau_quantile", 1.0)
    check_options(options, calibration)
    # One BLAS thread: results do not depend on the machine's or the shell's thread
    # count, and small per-step BLAS calls are fastest so anyway (see pipeline.replay).
    with threadpool_limits(BLAS_THREADS, user_api="blas"):
        return _run_online(
            student_file,
            recordings,
            Path(out),
            options,
            resume,
            quiet,
            calibration,
            on_checkpoint,
            on_loop_end,
            None if explain_dir is None else Path(explain_dir),
        )


#: BLAS threads the online loop runs with (part of the run's fingerprint).
BLAS_THREADS = 1


def _run_online(
    student_file: Path,
    recordings: list[Path],
    out: Path,
    options: dict[str, Any],
    resume: bool,
    quiet: bool,
    calibration: list[Path],
    on_checkpoint: Callable[[int], None] | None,
    on_loop_end: Callable[[], None] | None,
    explain_dir: Path | None,
) -> dict[str, Any]:
    from faultbed.detector.evaluation.vus import find_window, vus_pr
    from faultbed.detector.online.detector import OnlineDetector
    from faultbed.detector.online.journal import (
        AnswerJournal,
        load_checkpoint,
        save_checkpoint,
    )
    from faultbed.detector.online.operators import make_operator
    from faultbed.detector.online.replay import replay_samples, step_with_operator
    from faultbed.detector.online.strategies import ScoreMargin, make_strategy
    from faultbed.models.student import Student

    from faultbed.files import atomic_path, write_text

    if not Path(student_file).is_file():
        raise OSError(f"{student_file}: no such Student file")
    student = Student.load(student_file)
    # The questions' hints explain with the head as loaded (online/hints.py).
    hint_weights = np.array(student.head.w, dtype=np.float64, copy=True)
    # Checks every recording in one bounded pass; the data is read again in batches.
    stream = RecordingStream([Path(r) for r in recordings], tuple(student.channels))
    window_len = int(student.config.window)
    for path, size in zip(stream.paths, stream.sizes, strict=True):
        if size < window_len:
            raise ValueError(
                f"{path}: {size} sample{'s' if size != 1 else ''}; faultbed online needs at "
                f"least {window_len} per recording (one full window of the Student)"
            )
    n = stream.n
    every = int(options["checkpoint_every"])
    tau_rule = None
    if options["tau"] is None and calibration:
        tau, ref = calibrated_tau(
            student, calibration, options["tau_scale"], options["tau_quantile"]
        )
        tau_rule = {
            "calibration": [str(c) for c in calibration],
            "quantile_value": ref,
            "tau_scale": options["tau_scale"],
            "tau_quantile": options["tau_quantile"],
        }
    else:
        tau = options["tau"] if options["tau"] is not None else float("nan")
    tau_used = float(tau)

    seeds = np.random.SeedSequence(int(options["seed"])).spawn(2)
    op = None
    if options["strategy"] != "none":
        op = make_operator(
            options["operator"],
            flip_prob=options["flip_prob"],
            delay_s=options["delay_s"],
            budget=options["budget"],
            sample_rate_hz=stream.rate,
            seed=seeds[1],
        )
    journal: Any = None

    def journaled(a):
        known = journal.lookup(a.query_step)
        if known is None:
            journal.append(a)  # on disk before it touches the head
        elif known != a:
            raise ValueError(
                f"{journal_path}: journal answer for step {a.query_step} is "
                f"{known.value} (arriving at {known.arrive_step}), the operator now gives "
                f"{a.value} (at {a.arrive_step}): not the same run"
            )
        return a

    threshold = options.get("threshold")
    # The alarm threshold (--threshold, or the calibration's, faultbed run's rule): the
    # alarms of scores.parquet and their hints. Without either there are no alarms.
    alarm_threshold = threshold
    if threshold is None and calibration:
        alarm_threshold = calibrated_threshold(student, calibration)
    if options["strategy"] == "margin" and threshold is None:
        threshold = alarm_threshold
        tau_rule = {**(tau_rule or {}), "alarm_threshold": threshold}
    threshold = 0.0 if threshold is None else float(threshold)
    strategy = make_strategy(
        options["strategy"],
        tau=tau_used if np.isfinite(tau_used) else 0.0,  # unused by random / none
        p=options["p"],
        seed=seeds[0],
        ratio=options.get("ratio", 4.0),
        half_life=options.get("half_life_s", 20.0) * stream.rate,
        budget=options.get("share", 0.01),
        window=round(VARIABLE_WINDOW_S * stream.rate),
        threshold=threshold,
        margin=ScoreMargin.start_for(threshold),  # as in faultbed run
    )
    det = OnlineDetector(
        student,
        strategy,
        seed=seeds[0],
        max_pending=op.max_pending if op is not None else 16,
        low_memory=True,  # the process's memory budget (docs/command-line.md)
    )

    fingerprint = hashlib.sha256(
        json.dumps(
            {
                "student": _sha256_file(Path(student_file)),
                "recordings": [_sha256_file(Path(r)) for r in recordings],
                "calibration": [_sha256_file(c) for c in calibration],
                "options": options,
                "tau": tau_used if np.isfinite(tau_used) else None,
                "blas_threads": BLAS_THREADS,
                "layout": LAYOUT,
            },
            sort_keys=True,
        ).encode()
    ).hexdigest()

    # Everything is checked: only now is anything created.
    created = not out.exists()
    out = ensure_writable_dir(out)
    if explain_dir is not None:
        explain_dir = ensure_writable_dir(explain_dir)
    ckpt_path, journal_path, steps_path = out / CHECKPOINT, out / JOURNAL, out / STEPS
    made: list[Path] = []
    lock = FolderLock(out / LOCK)
    steps: StepLog | None = None
    try:
        if not (out / LOCK).exists():
            made.append(out / LOCK)
        lock.acquire()
        if not resume and any(p.exists() for p in (ckpt_path, journal_path, steps_path)):
            raise ValueError(f"{out}: already holds an online run; use --resume or another --out")
        # The lock is ours: no live process writes here, every temp file is stale.
        for name in (CHECKPOINT, SCORES, SUMMARY):
            for stale in out.glob(f".{name}.*.tmp"):  # a write cut by a kill
                stale.unlink(missing_ok=True)
        for path in (journal_path, steps_path):
            if not path.exists():
                made.append(path)
        journal = AnswerJournal(journal_path, fingerprint=fingerprint)
        steps = StepLog(steps_path)
    except BaseException:
        if journal is not None:
            journal.close()
        if steps is not None:
            steps.close()
        _remove_created(out, made, created)
        lock.release()
        raise
    try:
        start = 0
        if resume and ckpt_path.exists():
            arrays, meta = load_checkpoint(ckpt_path)
            if meta.get("fingerprint") != fingerprint:
                raise ValueError(
                    f"{ckpt_path}: checkpoint of another run "
                    "(different student, recordings or options)"
                )
            det.set_state(arrays, meta["detector"])
            if op is not None:
                op.set_state(meta["operator"])
            start = int(meta["step"])
            echo(f"resuming at step {start:,} of {n:,}", quiet=quiet)
        elif resume:
            echo(
                f"{ckpt_path}: no checkpoint yet, starting over (the journal is kept)", quiet=quiet
            )
        steps.truncate(start)  # records past the checkpoint are replayed again
        give_back_freed_memory()  # the load's and the check's temporaries

        def checkpoint(step: int) -> None:
            if on_checkpoint is not None:
                on_checkpoint(step)
            steps.sync()  # the records the checkpoint counts are on disk first
            arrays, meta = det.get_state(copy=False)
            save_checkpoint(
                ckpt_path,
                arrays,
                {
                    "step": step,
                    "n_steps": n,
                    "fingerprint": fingerprint,
                    "detector": meta,
                    "operator": None if op is None else op.get_state(),
                },
            )

        # Checkpoints at multiples of --checkpoint-every and at the end, for an
        # uninterrupted and a resumed run alike (fast mode batches between them).
        bounds = [*range((start // every + 1) * every, n, every), n] if start < n else []
        fast = bool(options.get("fast"))
        # Fast mode replays a checkpoint interval at once; the per-step loop reads small
        # blocks (a block of 4,096 rows of 47 channels is 1.5 MB) and cuts them at the
        # checkpoints.
        blocks = stream.batches(start, every if fast else min(every, READ_ROWS))
        bar = progress_bar(n - start, desc="online (batch)" if fast else "online", quiet=quiet)
        # Every recording is a mission: its window starts afresh (the one warm-up rule).
        starts = np.cumsum([0, *stream.sizes[:-1]]).tolist()

        def segment(k0: int, x: np.ndarray, lab: np.ndarray) -> None:
            if k0 in starts:
                det.new_mission()
            m = lab.size
            if fast:
                res = replay_samples(det, x, lab, op, on_answer=journaled)
                steps.append(res.score, res.uncertainty, res.asked, lab)
                return
            sc, un = np.full(m, np.nan), np.full(m, np.nan)
            ask = np.zeros(m, dtype=bool)
            for i in range(m):
                if op is None:
                    r = det.step(x[i])
                else:
                    r = step_with_operator(det, x[i], lab[i], op, on_answer=journaled)
                sc[i], un[i], ask[i] = r.score, r.uncertainty, r.ask
            steps.append(sc, un, ask, lab)

        try:
            k = start
            due = iter(bounds)
            next_checkpoint = next(due, None)
            for block in blocks:
                x, lab = block["data"], block["label"]
                m = lab.size
                inner = [c - k for c in (*starts, *bounds) if k < c < k + m]
                for a, b in itertools.pairwise(sorted({0, m, *inner})):
                    segment(k + a, x[a:b], lab[a:b])
                    if k + b == next_checkpoint:
                        checkpoint(next_checkpoint)
                        next_checkpoint = next(due, None)
                k += m
                bar.update(m)
        finally:
            bar.close()
            blocks.close()

        answers = {a.query_step: a.value for a in journal.all()}
        head_sha, head_updates = head_digest(det.head), int(getattr(det.head, "n_updates", 0))
        stats, L = det.stats, det.window
        # The detector (P alone is 8 k^2 bytes) is not needed past here: freed before
        # the final VUS-PR, whose inputs are the only arrays as long as the stream.
        det = None
        give_back_freed_memory()
        from faultbed.detector.online.hints import question_hint_texts

        asked = steps.column("asked").astype(bool)
        onsets = (
            alarm_onsets(steps, stream.sizes, float(alarm_threshold), L)
            if alarm_threshold is not None
            else np.zeros(0, dtype=np.int64)
        )
        events = asked.copy()
        events[onsets] = True
        hints = question_hint_texts(
            student, hint_weights, stream, events, explain_dir=explain_dir,
            alarms=set(onsets.tolist()),
        )  # fmt: skip
        questions = [q for q in sorted(hints) if asked[q]]
        alarms = [q for q in onsets.tolist() if q in hints]
        del asked, events
        journal.record_hints(
            [(q, "question", hints[q]) for q in questions]
            + [(q, "alarm", hints[q]) for q in alarms]
        )
        if explain_dir is not None:
            echo(f"{len(hints):,} question and alarm figures -> {explain_dir}", quiet=quiet)
        for what, found in (("question", questions), ("alarm", alarms)):
            for q in found[:HINT_LINES]:
                echo(f"{what} at step {q:,}: {hints[q]}", quiet=quiet)
            if len(found) > HINT_LINES:
                more = len(found) - HINT_LINES
                echo(f"... {more:,} more {what}s (scores.parquet, column hint)", quiet=quiet)
        student = None
        give_back_freed_memory()
        if on_loop_end is not None:
            on_loop_end()
        window = find_window(stream.first_channel)
        # The evaluation's rule: each mission's first L - 1 steps are not scored (and
        # a step whose features were not finite has no score either).
        lab_s, sc_s, counts = vus_inputs(steps, stream.sizes, L)
        scored_any = lab_s.size > 0
        final = vus_pr(lab_s, sc_s, window, undefined="nan") if scored_any else float("nan")
        del sc_s
        const = (
            vus_pr(lab_s, np.zeros(lab_s.size), window, undefined="nan")
            if scored_any
            else float("nan")
        )
        del lab_s
        n_asked = counts["asked"]
        n_answers = len(answers)
        summary = {
            "vus_pr": final,
            "vus_pr_constant": const,
            "vus_window": window,
            "interventions": n_asked,
            "answers": n_answers,
            "unanswered": n_asked - n_answers,
            "n_steps": n,
            "n_scored": counts["scored"],
            # The mean of 0/1 labels, as label.mean() gives it (an exact integer sum).
            "anomaly_ratio": counts["positive"] / n if n else float("nan"),
            "missions": list(dict.fromkeys(stream.missions())),
            "recordings": [str(r) for r in recordings],
            "student": str(student_file),
            "options": options,
            "tau": tau_used if np.isfinite(tau_used) else None,
            "tau_rule": tau_rule,
            "alarm_threshold": None if alarm_threshold is None else float(alarm_threshold),
            "alarms": int(onsets.size) if alarm_threshold is not None else None,
            "blas_threads": BLAS_THREADS,
            "stats": stats,
            "head_sha256": head_sha,
            "head_updates": head_updates,
        }
        with atomic_path(out / SCORES, what="the scores", durable=True) as tmp:
            with open(tmp, "wb") as f:
                write_scores(f, steps, stream, answers, hints, alarm_threshold, L)
        text = json.dumps(_no_nan(summary), indent=2, allow_nan=False) + "\n"
        write_text(out / SUMMARY, text, what="the summary")
        return summary
    finally:
        journal.close()
        steps.close()
        lock.release()  # also released by the OS on any exit, kill -9 included


def vus_inputs(
    steps: StepLog, sizes: list[int], window: int
) -> tuple[np.ndarray, np.ndarray, dict[str, int]]:
    """Labels (int8) and scores (float64) of the scored steps, read from the step log.

    Two passes over the log in blocks: the first counts the scored steps, the second
    fills arrays of exactly that size, so the stream's length costs 9 bytes a scored
    step and nothing more (no full-length mask, score or label copies). Also returns
    the counts of the summary: ``scored``, ``asked`` and ``positive`` (label 1).
    """
    starts = np.cumsum([0, *sizes[:-1]]).astype(np.int64)
    n = int(sum(sizes))
    counts = {"scored": 0, "asked": 0, "positive": 0}

    def blocks():
        for a in range(0, n, SCORE_ROWS):
            b = min(n, a + SCORE_ROWS)
            rec = steps.read(a, b)
            k = np.arange(a, b, dtype=np.int64)
            # Offset of each step in its own mission (the one warm-up rule of scored_steps).
            off = k - starts[np.searchsorted(starts, k, side="right") - 1]
            yield rec, (off >= window - 1) & np.isfinite(rec["score"])

    for rec, ok in blocks():
        counts["scored"] += int(ok.sum())
        counts["asked"] += int(rec["asked"].sum())
        counts["positive"] += int((rec["label"] == 1).sum())
    lab_s = np.empty(counts["scored"], dtype=STEP_RECORD["label"])
    sc_s = np.empty(counts["scored"], dtype=STEP_RECORD["score"])
    j = 0
    for rec, ok in blocks():
        m = int(ok.sum())
        lab_s[j : j + m], sc_s[j : j + m] = rec["label"][ok], rec["score"][ok]
        j += m
    return lab_s, sc_s, counts


def alarm_onsets(steps: StepLog, sizes: list[int], threshold: float, window: int) -> np.ndarray:
    """The steps where an alarm starts: a scored step (the evaluation's rule) whose score
    reaches ``threshold`` while the step before it in its mission did not (or was not
    scored). Read from the step log in blocks; returns the sorted steps (int64)."""
    starts = np.cumsum([0, *sizes[:-1]]).astype(np.int64)
    n = int(sum(sizes))
    out = []
    before = False  # the previous step's alarm state
    for a in range(0, n, SCORE_ROWS):
        b = min(n, a + SCORE_ROWS)
        score = steps.read(a, b)["score"]
        k = np.arange(a, b, dtype=np.int64)
        off = k - starts[np.searchsorted(starts, k, side="right") - 1]
        on = (off >= window - 1) & np.isfinite(score) & (score >= threshold)
        prev = np.r_[before, on[:-1]] & (off > 0)  # a mission starts with no alarm before
        out.append(k[on & ~prev])
        before = bool(on[-1])
    return np.concatenate(out) if out else np.zeros(0, dtype=np.int64)


def write_scores(
    f: Any,
    steps: Any,
    stream: Any,
    answers: dict[int, float],
    hints: dict[int, str] | None = None,
    alarm_threshold: float | None = None,
    window: int = 1,
) -> None:
    """Write scores.parquet from the step log, one row group per block of steps.

    ``stream`` needs ``rate``, ``sizes`` and ``missions()``; ``answers`` maps an asked
    step to the operator's answer, ``hints`` an asked step or an alarm's first step to
    its top channels (:mod:`faultbed.detector.online.hints`; null elsewhere). With an
    ``alarm_threshold``, ``alarm`` says whether each scored step's score reaches it
    (each mission's first ``window - 1`` steps are not scored); null without one."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from faultbed.columns import from_numpy, repeated_string

    schema = pa.schema(
        [
            ("step", pa.int64()),
            ("t", pa.float64()),
            ("mission", pa.string()),
            ("score", pa.float64()),
            ("uncertainty", pa.float64()),
            ("asked", pa.bool_()),
            ("answer", pa.float64()),
            ("label", pa.int8()),
            ("alarm", pa.bool_()),
            ("hint", pa.string()),
        ]
    )
    hints = hints or {}
    hint_steps = np.array(sorted(hints), dtype=np.int64)
    queries = np.array(sorted(answers), dtype=np.int64)
    values = np.array([answers[q] for q in queries.tolist()], dtype=np.float64)
    sink = pa.PythonFile(f, mode="w")
    # Dictionary encoding only where values repeat: on the float columns pyarrow's
    # dictionary builders grew with the stream (~80 MB at 1.8M steps) for no gain.
    with pq.ParquetWriter(sink, schema, use_dictionary=["mission", "asked", "label"]) as writer:
        k = 0
        for mission, size in zip(stream.missions(), stream.sizes, strict=True):
            for j in range(0, size, SCORE_ROWS):
                m = min(SCORE_ROWS, size - j)
                rec = steps.read(k, k + m)
                step = np.arange(k, k + m, dtype=np.int64)
                answer = np.full(m, np.nan)
                lo, hi = np.searchsorted(queries, [k, k + m])
                answer[queries[lo:hi] - k] = values[lo:hi]
                t = np.arange(j, j + m, dtype=np.float64) / stream.rate
                if alarm_threshold is None:
                    alarm = pa.nulls(m, pa.bool_())
                else:
                    sc = rec["score"]
                    on = (np.arange(j, j + m) >= window - 1) & np.isfinite(sc)
                    alarm = from_numpy(on & (sc >= alarm_threshold))
                table = pa.table(
                    {
                        "step": from_numpy(step),
                        "t": from_numpy(t),
                        "mission": repeated_string(mission, m),
                        "score": from_numpy(rec["score"]),
                        "uncertainty": from_numpy(rec["uncertainty"]),
                        "asked": from_numpy(rec["asked"].astype(bool)),
                        "answer": from_numpy(answer),
                        "label": from_numpy(rec["label"]),
                        "alarm": alarm,
                        "hint": _hint_column(hints, hint_steps, k, m),
                    },
                    schema=schema,
                )
                writer.write_table(table)
                del table
                give_back_arrow_memory()  # what pyarrow kept of the row group
                k += m


def _hint_column(hints: dict[int, str], steps: np.ndarray, k: int, m: int) -> Any:
    """The ``hint`` column of steps ``k .. k + m - 1``: null except at hinted steps
    (built from buffers: ``pa.array`` of Python strings would import pandas)."""
    from faultbed.columns import sparse_strings

    lo, hi = np.searchsorted(steps, [k, k + m])
    return sparse_strings({q - k: hints[q] for q in steps[lo:hi].tolist()}, m)


#: Questions whose hints the verb prints (the rest are in scores.parquet).
HINT_LINES = 5
#: Rows per row group of scores.parquet, and per block read back from the step log
#: (bounded memory when writing a long stream: ~14 MB at any length; 65,536 rows took
#: ~20 MB).
SCORE_ROWS = 16_384
#: Version of the run folder's layout (part of the fingerprint: an older run is refused).
LAYOUT = 3


def _remove_created(out: Path, made: list[Path], created: bool) -> None:
    """Undo a start that failed before its first step: its files, and the folder if new."""
    for path in made:
        for p in (path, Path(f"{path}-wal"), Path(f"{path}-shm")):
            p.unlink(missing_ok=True)
    if created:
        try:
            out.rmdir()
        except OSError:
            pass  # someone put something else there


def _no_nan(obj: Any) -> Any:
    """NaN becomes null (JSON has no NaN)."""
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _no_nan(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_no_nan(v) for v in obj]
    return obj
