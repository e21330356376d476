"""Teacher score files, and the recordings a Teacher is fitted on or scores.

A score file ``NAME.scores.parquet`` sits beside the recording ``NAME.parquet`` (or in
another folder): columns ``t`` (float64 seconds, as in the recording) and ``score``
(float64, one finite value per step, higher = more anomalous), and Parquet metadata
``faultbed`` naming the Teacher. It is written atomically, so an existing score file
is replaced only once the new one is complete.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from faultbed.files import atomic_path

SCORES_SUFFIX = ".scores.parquet"


def expand_recordings(paths: tuple[str, ...]) -> list[Path]:
    """Files named, and the ``*.parquet`` recordings (not score files) of folders named."""
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            found = sorted(f for f in p.glob("*.parquet") if not f.name.endswith(SCORES_SUFFIX))
            if not found:
                raise OSError(f"{p}: no recordings (*.parquet) in this folder")
            out.extend(found)
        elif p.is_file():
            out.append(p)
        else:
            raise OSError(f"{p}: no such file or folder")
    if not out:
        raise ValueError("no recordings given")
    return out


def read_recording(path: Path):  # -> scenarios.recording.Recording
    """Read one recording (errors name the file)."""
    from faultbed.scenarios.recording import Recording

    return Recording.read(path)


def select_channels(rec, channels: tuple[str, ...], path: Path) -> np.ndarray:
    """The recording's data in ``channels`` order; ValueError naming a missing channel."""
    index = {c: i for i, c in enumerate(rec.channels)}
    missing = [c for c in channels if c not in index]
    if missing:
        more = f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""
        raise ValueError(f"{path}: has no channel {missing[0]!r}{more} that the Teacher needs")
    return rec.data[:, [index[c] for c in channels]]


def scores_path(recording: Path, out: Path | None) -> Path:
    """Where the scores of ``recording`` go.

    Examples
    --------
    >>> scores_path(Path("runs/a_seed0.parquet"), None).as_posix()
    'runs/a_seed0.scores.parquet'
    >>> scores_path(Path("runs/a_seed0.parquet"), Path("out")).as_posix()
    'out/a_seed0.scores.parquet'
    """
    name = recording.name
    stem = name[: -len(".parquet")] if name.endswith(".parquet") else name
    return (out if out is not None else recording.parent) / f"{stem}{SCORES_SUFFIX}"


def write_scores(path: Path, t: np.ndarray, score: np.ndarray, meta: dict) -> Path:
    """Write ``t`` and ``score`` columns atomically, with ``faultbed`` metadata."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.table(
        {"t": pa.array(np.asarray(t, np.float64)), "score": pa.array(np.asarray(score, np.float64))}
    )
    table = table.replace_schema_metadata({b"faultbed": json.dumps(meta).encode()})
    with atomic_path(path, what="the scores") as tmp:
        pq.write_table(table, tmp)
    return path
