"""What a fault-free twin tells: which channels each fault moved, and when it shows.

A faulty recording and its twin are the same mission, seed for seed, so their
difference is the fault's doing and nothing else. From it, by a rule whose constants
are fixed here (and were fixed before any explanation or detector was scored):

- each channel's **nominal spread** ``s_c``: the robust standard deviation of the
  twin's channel over the mission, ``1.4826 * MAD``, floored at
  ``1e-3 * max(1, |median|)`` (a channel that never moves, such as ``gnss.fix`` under a
  clear sky, would otherwise make any change infinite);
- the **deviation** at step ``k``: ``d_kc = |faulty_kc - twin_kc| / s_c``, capped at
  :data:`CAP` (100); a channel that is NaN in one recording and not in the other (a
  GNSS position without a fix) deviates by the cap, NaN in both by 0;
- a fault window's **deviation score** per channel: the mean of ``d_kc`` over the
  window's steps; its **affected channels**: those scoring at least
  :data:`AFFECTED_AT` (1 nominal spread), strongest first;
- the **observable** label: 1 at a step inside an injected window (``label`` 1) where
  some channel deviates by at least :data:`OBSERVABLE_AT` (3 nominal spreads). An
  overload while the robot waits at a waypoint is injected but not observable there.

The robot is closed-loop: its speed controller reads the wheel encoders and the
waypoint follower the odometry, so a sensor fault can move the commands and, through
them, every wheel (an encoder dropout on one wheel moves about 35 of the 47 channels).
The affected channels are what the fault moved in this closed loop, not only the
sensor it hit.

``faultbed generate --twin`` writes the result beside each faulty recording as
``<stem>.truth.json`` (:func:`write_truth`); ``faultbed inspect`` shows it;
docs/recording-format.md describes the file.

Examples
--------
>>> from faultbed.scenarios.schema import load_scenario
>>> s = load_scenario("nominal").with_duration(20).with_faults(
...     ["power_drain:start=5,duration=10,resistance_ohm=8"])
>>> t = ground_truth(s.simulate(1), s.twin().simulate(1))
>>> t["windows"][0]["affected"][:2]
['battery.current', 'battery.power']
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "AFFECTED_AT",
    "CAP",
    "OBSERVABLE_AT",
    "deviations",
    "ground_truth",
    "read_truth",
    "truth_path",
    "write_truth",
]

FORMAT = "faultbed-truth"
VERSION = 1
#: Deviations are capped here (in nominal spreads); a NaN against a value counts this.
CAP = 100.0
#: A channel is affected by a window when its mean deviation there reaches this.
AFFECTED_AT = 1.0
#: A step of an injected window is observable when some channel deviates this much.
OBSERVABLE_AT = 3.0


def _spread(twin: np.ndarray) -> np.ndarray:
    with np.errstate(all="ignore"):
        med = np.nanmedian(twin, axis=0)
        mad = 1.4826 * np.nanmedian(np.abs(twin - med), axis=0)
    floor = 1e-3 * np.maximum(1.0, np.abs(np.nan_to_num(med)))
    return np.maximum(np.nan_to_num(mad), floor)


def deviations(faulty: np.ndarray, twin: np.ndarray) -> np.ndarray:
    """(T, C) deviations ``d_kc`` in nominal spreads (module notes)."""
    f, t = np.asarray(faulty, dtype=np.float64), np.asarray(twin, dtype=np.float64)
    if f.shape != t.shape:
        raise ValueError(f"twin has shape {t.shape}, the faulty recording {f.shape}")
    with np.errstate(invalid="ignore"):
        d = np.abs(f - t) / _spread(t)
    fn, tn = np.isnan(f), np.isnan(t)
    d[fn & tn] = 0.0
    d[fn ^ tn] = CAP
    return np.minimum(d, CAP)


def ground_truth(faulty: Any, twin: Any) -> dict[str, Any]:
    """The ground truth of a faulty recording from its twin (module notes).

    Returns a JSON-ready dict: the rule's constants, per fault window its affected
    channels and every channel's deviation score, and the observable label as runs of
    steps ``[start, end)``.

    Raises
    ------
    ValueError
        When the twin is not this recording's (other channels, length or seed, or
        it carries fault labels).
    """
    if tuple(faulty.channels) != tuple(twin.channels):
        raise ValueError("twin: its channels differ from the faulty recording's")
    if faulty.n_samples != twin.n_samples or faulty.meta.get("seed") != twin.meta.get("seed"):
        raise ValueError("twin: not the same mission (length or seed differ)")
    if np.any(np.asarray(twin.label) != 0):
        raise ValueError("twin: it has fault labels; expected the fault-free twin")
    d = deviations(faulty.data, twin.data)
    channels = list(faulty.channels)
    rate = float(faulty.sample_rate_hz)
    label = np.asarray(faulty.label) > 0
    windows = []
    for w in faulty.fault_windows:
        a = max(0, round(w["start"] * rate))
        b = min(faulty.n_samples, max(a + 1, round(w["end"] * rate)))
        score = d[a:b].mean(axis=0)
        order = np.argsort(-score, kind="stable")
        steps = label[a:b]
        obs = (d[a:b].max(axis=1) >= OBSERVABLE_AT) & steps
        windows.append(
            {
                "name": w["name"],
                "kind": w["kind"],
                "start": w["start"],
                "end": w["end"],
                "affected": [channels[i] for i in order if score[i] >= AFFECTED_AT],
                "scores": {channels[i]: round(float(score[i]), 6) for i in order},
                "observable_share": float(obs.sum() / steps.sum()) if steps.any() else 0.0,
            }
        )
    observable = label & (d.max(axis=1) >= OBSERVABLE_AT)
    edges = np.flatnonzero(np.diff(np.r_[0, observable.astype(np.int8), 0]))
    return {
        "format": FORMAT,
        "version": VERSION,
        "rule": {
            "spread": "1.4826 * MAD of the twin's channel over the mission, floored at "
            "1e-3 * max(1, |median|)",
            "cap": CAP,
            "affected_at": AFFECTED_AT,
            "observable_at": OBSERVABLE_AT,
        },
        "windows": windows,
        "observable_runs": [[int(a), int(b)] for a, b in zip(edges[::2], edges[1::2], strict=True)],
        "observable_steps": int(observable.sum()),
        "labelled_steps": int(label.sum()),
    }


def truth_path(recording: str | Path) -> Path:
    """Where the ground truth of ``recording`` lives: ``<stem>.truth.json`` beside it."""
    p = Path(recording)
    return p.with_name(p.stem + ".truth.json")


def write_truth(faulty_path: str | Path, twin_path: str | Path) -> Path:
    """Compute the ground truth of a written faulty recording and its twin; write it."""
    from faultbed.scenarios.recording import Recording

    from faultbed.files import write_text

    truth = ground_truth(Recording.read(faulty_path), Recording.read(twin_path))
    truth["twin"] = Path(twin_path).name
    return write_text(truth_path(faulty_path), json.dumps(truth, indent=1) + "\n")


def read_truth(recording: str | Path) -> dict[str, Any] | None:
    """The ground truth beside ``recording``, or None if there is none.

    Raises
    ------
    ValueError
        When the file is not a faultbed ground truth of a known version.
    """
    p = truth_path(recording)
    if not p.is_file():
        return None
    try:
        doc = json.loads(p.read_text("utf-8"))
    except (OSError, ValueError) as exc:
        raise ValueError(f"{p}: not a readable ground truth ({exc})") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise ValueError(f"{p}: not a faultbed ground truth (format {FORMAT!r})")
    if doc.get("version") != VERSION:
        raise ValueError(f"{p}: ground truth version {doc.get('version')!r}; expected {VERSION}")
    return doc
