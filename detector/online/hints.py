"""Hints for the operator: the channels that drive the Student's score at each question
and at each alarm's first step.

``faultbed online`` asks about a step; the operator faces every channel. After the
replay, :func:`question_hints` explains each asked step by the head's contributions
(:func:`faultbed.models.attribution.head`, about half a millisecond a question at
k = 2,000) and names its top channels with their shares, for the ``hint`` column of
``scores.parquet`` and the lines the verb prints.

The hints are computed from the recordings and the step log alone, in one more
sequential pass, with the Student's head weights as loaded: the same in the per-step
and the ``--fast`` mode, and after a resume (nothing of them is in a checkpoint). A
hint therefore says what drives the offline Student's score, not what the head has
learnt since; each window is taken from its own L samples (a GNSS gap is filled within
the window only). docs/method.md, "Which channels: explanations", measures the route.

Examples
--------
>>> format_hint([("battery.current", 0.62), ("battery.voltage", 0.3)])
'battery.current 62%, battery.voltage 30%'
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["EXPLAIN_SPAN_S", "format_hint", "question_hint_texts", "question_hints"]

#: Seconds before a question that its figure shows (``faultbed online --explain-dir``).
EXPLAIN_SPAN_S = 5.0

#: Rows per block of the hints' pass over the stream (small: it runs beside the rest
#: of the session's memory, and a block of 4,096 rows of 47 channels is 1.5 MB).
HINT_ROWS = 4096


def format_hint(top: Sequence[tuple[str, float]]) -> str:
    """``name share%`` of each top channel, comma-separated."""
    return ", ".join(f"{c} {share:.0%}" for c, share in top)


def question_hints(
    student: Any,
    weights: np.ndarray,
    stream: Any,
    asked: np.ndarray,
    *,
    k: int = 3,
    span: int = 0,
    on_question: Callable[[int, list[tuple[str, float]], np.ndarray], None] | None = None,
) -> dict[int, list[tuple[str, float]]]:
    """The top ``k`` channels of every asked step of ``stream`` (a
    :class:`~faultbed.detector.evaluation.streams.RecordingStream` in the Student's
    channel order), by the head's contributions with ``weights``.

    ``asked`` is the (n_steps,) flag of the step log. A step without a full window in
    its own mission (never asked by the evaluation's rule) gets no hint. With
    ``on_question``, each hinted step also calls ``on_question(step, top, recent)``,
    ``recent`` the raw samples of its mission's last ``span`` steps up to it (fewer
    near the mission's start), in the Student's channel order (for the figures of
    ``faultbed online --explain-dir``).
    """
    from faultbed.models.attribution import channel_map, head, top_channels

    queries = np.flatnonzero(np.asarray(asked, bool))
    if queries.size == 0:
        return {}
    channel_map(student)  # once, not per question
    L = int(student.config.window)
    keep = max(L, int(span))  # samples a question looks back on, its own included
    starts = np.cumsum([0, *stream.sizes])
    out: dict[int, list[tuple[str, float]]] = {}
    tail = np.empty((0, len(student.channels)))
    k0 = 0
    mission = 0
    pending = iter(queries.tolist())
    q = next(pending, None)
    for block in stream.batches(0, HINT_ROWS):
        x = np.asarray(block["data"], np.float64)
        # Cut at mission starts: a window never reaches into the previous mission.
        cuts = [c - k0 for c in starts[1:-1] if k0 < c < k0 + len(x)]
        for a, b in zip([0, *cuts], [*cuts, len(x)], strict=True):
            if k0 + a == starts[mission + 1]:
                mission += 1
                tail = tail[:0]
            part = np.concatenate([tail, x[a:b]])
            first = k0 + a - len(tail)  # global step of part[0]
            while q is not None and q < k0 + b:
                i = q - first
                if i >= L - 1:
                    att = head(student, part, i, weights)
                    out[q] = top_channels(att, student.channels, k)
                    if on_question is not None:
                        on_question(q, out[q], part[max(0, i - span + 1) : i + 1])
                q = next(pending, None)
            tail = part[-(keep - 1) :] if keep > 1 else part[:0]
        k0 += len(x)
        if q is None:
            break
    return out


def question_hint_texts(
    student: Any,
    weights: np.ndarray,
    stream: Any,
    asked: np.ndarray,
    *,
    explain_dir: Path | None = None,
    alarms: set[int] | None = None,
) -> dict[int, str]:
    """:func:`question_hints` as the text of ``scores.parquet``'s ``hint`` column, and,
    with ``explain_dir`` (an existing folder), one figure per flagged step there,
    ``question-<step>.png`` (``alarm-<step>.png`` for a step of ``alarms`` that is no
    question): its top channels over the last :data:`EXPLAIN_SPAN_S` seconds against
    the Student's training band, mean plus and minus three standard deviations
    (:class:`faultbed.detector.plotting.QuestionFigures`)."""
    alarms = alarms or set()
    draw, figures = None, None
    if explain_dir is not None:
        from faultbed.detector.plotting import QuestionFigures

        mean, scale = student.scaler.mean, student.scaler.scale
        band = (mean - 3.0 * scale, mean + 3.0 * scale)
        figures = QuestionFigures(student.channels, band, stream.rate, student.config.window)

        def draw(q: int, top: list[tuple[str, float]], recent: np.ndarray) -> None:
            what = "alarm" if q in alarms and not asked[q] else "question"
            title = f"{what} at step {q:,}: {format_hint(top)}"
            figures.write(Path(explain_dir) / f"{what}-{q:09d}.png", recent, top, title)

    try:
        span = round(EXPLAIN_SPAN_S * stream.rate)
        found = question_hints(student, weights, stream, asked, span=span, on_question=draw)
    finally:
        if figures is not None:
            figures.close()
    return {q: format_hint(top) for q, top in found.items()}
