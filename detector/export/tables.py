"""A recording as CSV: faultbed's own columns, or TSB-AD's layout.

``csv``: columns ``t``, every channel in the recording's order, ``label``, ``fault``
(the Parquet file's columns, in the same order), one row per sample; floats are
written in Python's shortest round-trip form, NaN as ``NaN``; a sidecar
``<name>.meta.json`` holds the recording's metadata (units, faults, scenario).

``tsb-ad``: TSB-AD's multivariate layout (what its ``main.py`` reads with
``df.iloc[:, 0:-1]`` and ``df['Label']``): the channel columns, then ``Label``; no
time column, no NaN (TSB-AD drops rows holding NaN, which would shift the labels),
so a missing value holds the channel's last finite value (0 before any). The file
name follows TSB-AD's ``..._tr_<N>_1st_<M>.csv`` rule: N samples of fault-free
lead-in usable for training, M the index of the first faulty sample (the sample
count when there is none).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
from faultbed.scenarios.recording import Recording

CHUNK = 4096  # rows formatted at once: bounded memory for long recordings


def _fmt(x: float) -> str:
    return repr(x) if x == x else "NaN"


def _quote(s: str) -> str:
    if any(ch in s for ch in ',"\n\r'):
        return '"' + s.replace('"', '""') + '"'
    return s


def hold_nan(col: np.ndarray) -> np.ndarray:
    """Replace each non-finite value by the last finite one before it (0 before any).

    Examples
    --------
    >>> hold_nan(np.array([np.nan, 1.0, np.nan, np.inf, 2.0])).tolist()
    [0.0, 1.0, 1.0, 1.0, 2.0]
    """
    col = np.asarray(col, np.float64)
    ok = np.isfinite(col)
    idx = np.where(ok, np.arange(col.size), -1)
    np.maximum.accumulate(idx, out=idx)
    return np.where(idx >= 0, col[np.maximum(idx, 0)], 0.0)


def _rows(
    columns: list[np.ndarray], extra: list[Callable[[int], str]], n: int
) -> Iterator[tuple[int, str]]:
    for a in range(0, n, CHUNK):
        b = min(n, a + CHUNK)
        cols = [list(map(_fmt, col[a:b].tolist())) for col in columns]
        cols += [[f(k) for k in range(a, b)] for f in extra]
        yield b - a, "".join(",".join(r) + "\n" for r in zip(*cols, strict=True))


def write_csv(
    rec: Recording, path: Path, *, on_progress: Callable[[int], None] | None = None
) -> Path:
    """Write ``rec`` as faultbed CSV at ``path`` (plain write; callers make it atomic)."""
    label = rec.label
    fault = rec.fault
    header = ",".join(_quote(c) for c in ("t", *rec.channels, "label", "fault")) + "\n"
    with open(path, "w", encoding="utf-8", newline="") as f:
        f.write(header)
        extra = [lambda k: str(int(label[k])), lambda k: _quote(fault[k])]
        for done, text in _rows([rec.t, *rec.data.T], extra, rec.n_samples):
            f.write(text)
            if on_progress is not None:
                on_progress(done)
    return path


def metadata_json(rec: Recording, source: str) -> str:
    """The CSV's sidecar: the recording's metadata plus the column list and NaN rule."""
    meta = dict(rec.meta)
    meta["csv"] = {
        "source": source,
        "columns": ["t", *rec.channels, "label", "fault"],
        "nan": "written as NaN (GNSS channels without a fix)",
    }
    return json.dumps(meta, indent=1, sort_keys=True)


def tsb_ad_split(label: np.ndarray) -> tuple[int, int]:
    """TSB-AD's (train length, first anomaly index) for a label vector.

    Examples
    --------
    >>> tsb_ad_split(np.array([0, 0, 1, 0])), tsb_ad_split(np.zeros(3))
    ((2, 2), (3, 3))
    """
    hits = np.flatnonzero(np.asarray(label) > 0)
    first = int(hits[0]) if hits.size else len(label)
    return first, first


def tsb_ad_name(stem: str, label: np.ndarray) -> str:
    """The TSB-AD file name: dots in ``stem`` become ``-`` (TSB-AD splits on ``.``).

    Examples
    --------
    >>> tsb_ad_name("drain.seed3", np.array([0, 0, 1]))
    'drain-seed3_tr_2_1st_2.csv'
    """
    tr, first = tsb_ad_split(label)
    return f"{stem.replace('.', '-')}_tr_{tr}_1st_{first}.csv"


def write_tsb_ad(
    rec: Recording, path: Path, *, on_progress: Callable[[int], None] | None = None
) -> Path:
    """Write ``rec`` in TSB-AD's layout at ``path`` (plain write; callers make it atomic)."""
    if "Label" in rec.channels:
        raise ValueError("a channel named 'Label' clashes with TSB-AD's label column")
    label = rec.label
    header = ",".join(_quote(c) for c in (*rec.channels, "Label")) + "\n"
    with open(path, "w", encoding="utf-8", newline="") as f:
        f.write(header)
        cols = [hold_nan(col) for col in rec.data.T]
        for done, text in _rows(cols, [lambda k: str(int(label[k]))], rec.n_samples):
            f.write(text)
            if on_progress is not None:
                on_progress(done)
    return path
