"""The Teacher directory's ``faultbed.json`` manifest, and checks on Teacher inputs.

Every Teacher directory holds ``faultbed.json``: ``format = "faultbed-teacher"``,
``version``, ``kind`` (``tspulse``, ``pca``, ``ensemble``, ``residual``), ``channels``
and the Teacher's own settings. Arrays live beside it, in a file that loads without
pickle.

Scores: a non-finite value inside a Teacher (an overflow on a 1e30 spike, a NaN
weight) never becomes a *normal* score: :func:`finite_scores` maps NaN and +-inf to
the largest float, the most anomalous value a score can take.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from faultbed.files import write_text

MANIFEST = "faultbed.json"
FORMAT = "faultbed-teacher"
VERSION = 1


def write_manifest(directory: Path, kind: str, channels: Sequence[str], **fields: Any) -> Path:
    """Write ``faultbed.json`` into ``directory`` (created if needed); returns its path."""
    directory = Path(directory)
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OSError(
            f"{directory}: cannot create the Teacher directory ({exc.strerror})"
        ) from None
    doc = {"format": FORMAT, "version": VERSION, "kind": kind, "channels": list(channels)}
    doc.update(fields)
    return write_text(
        directory / MANIFEST,
        json.dumps(doc, indent=2, allow_nan=False) + "\n",
        what="the Teacher manifest",
        durable=False,
    )


def read_versioned_json(
    path: Path, fmt: str, version: int, *, not_format: str = ""
) -> dict[str, Any]:
    """A JSON object whose ``format`` is ``fmt`` and ``version`` is ``version``.

    The one reader of faultbed's manifests (Teacher directories, the pretrained
    TSPulse). ``not_format`` ends the message of a wrong format (what the file is not).

    Raises
    ------
    ValueError
        Naming ``path`` and the field, when the file is not valid JSON, not an object,
        or of another format or version.
    """
    try:
        doc = json.loads(Path(path).read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(doc, dict) or doc.get("format") != fmt:
        raise ValueError(f"{path}: field 'format' is not {fmt!r}{not_format}")
    if doc.get("version") != version:
        raise ValueError(f"{path}: field 'version' is {doc.get('version')!r}, expected {version}")
    return doc


def read_manifest(directory: Path, kind: str | None = None) -> dict[str, Any]:
    """Read and check ``faultbed.json``; ``kind``, when given, must match.

    Raises
    ------
    OSError
        The directory or its manifest is missing.
    ValueError
        The manifest is not a faultbed Teacher's, or of another version or kind.
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise OSError(f"{directory}: no such Teacher directory")
    path = directory / MANIFEST
    if not path.is_file():
        raise OSError(f"{directory}: not a faultbed Teacher directory (no {MANIFEST})")
    doc = read_versioned_json(path, FORMAT, VERSION, not_format="; not a faultbed Teacher")
    if kind is not None and doc.get("kind") != kind:
        raise ValueError(f"{path}: field 'kind' is {doc.get('kind')!r}, expected {kind!r}")
    channels = doc.get("channels")
    if not isinstance(channels, list) or not all(isinstance(c, str) for c in channels):
        raise ValueError(f"{path}: field 'channels' must be a list of channel names")
    return doc


def check_series(
    x: np.ndarray, n_channels: int, min_length: int, what: str = "series"
) -> np.ndarray:
    """Return ``x`` as a (T, C) float64 array, or raise a one-line ValueError."""
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2:
        raise ValueError(f"{what}: expected a (T, C) array, got shape {x.shape}")
    if x.shape[1] != n_channels:
        raise ValueError(
            f"{what}: has {x.shape[1]} channels, the Teacher was built for {n_channels}"
        )
    if x.shape[0] < min_length:
        raise ValueError(
            f"{what}: {x.shape[0]} steps is shorter than the Teacher's window of {min_length}"
        )
    return x


def holdout_split(
    series: Sequence[np.ndarray], fraction: float, min_length: int
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Split each series in time: the last ``fraction`` (at least ``min_length``
    steps) is held out for early stopping and calibration. A series too short to
    split goes whole to training. Raises if nothing can be held out."""
    if not 0.0 < fraction < 1.0:
        raise ValueError(f"holdout fraction must be in (0, 1), got {fraction}")
    train, held = [], []
    for x in series:
        n_hold = max(math.ceil(fraction * x.shape[0]), min_length)
        if x.shape[0] - n_hold >= min_length:
            train.append(x[: x.shape[0] - n_hold])
            held.append(x[x.shape[0] - n_hold :])
        else:
            train.append(x)
    if not held:
        longest = max(x.shape[0] for x in series)
        raise ValueError(
            f"training series are too short to hold out nominal data for calibration: "
            f"the longest has {longest} steps, need at least {2 * min_length}"
        )
    return train, held


def check_channels(channels: Sequence[str]) -> tuple[str, ...]:
    """Channel names as a tuple of unique non-empty strings."""
    ch = tuple(channels)
    if not ch or not all(isinstance(c, str) and c for c in ch):
        raise ValueError("channels must be a non-empty sequence of channel names")
    if len(set(ch)) != len(ch):
        dup = sorted({c for c in ch if ch.count(c) > 1})
        raise ValueError(f"duplicate channel names: {dup}")
    return ch


#: What every non-finite score becomes: the most anomalous finite value.
WORST_SCORE = float(np.finfo(np.float64).max)


def finite_scores(s: np.ndarray) -> np.ndarray:
    """``s`` as float64 with every NaN or infinity replaced by :data:`WORST_SCORE`.

    A non-finite score means the Teacher's arithmetic broke down on that step, which
    is itself anomalous: it must rank above every finite score, never at 0.

    Examples
    --------
    >>> finite_scores(np.array([0.5, np.nan, -np.inf, np.inf]))[1:].tolist() == [WORST_SCORE] * 3
    True
    """
    s = np.array(s, dtype=np.float64)
    s[~np.isfinite(s)] = WORST_SCORE
    return s


def load_npz(path: Path) -> dict[str, np.ndarray]:
    """Every array of a plain ``.npz`` (no pickle), or one ValueError naming the file.

    A truncated or corrupted file fails in many ways (``BadZipFile``, ``EOFError``,
    a CRC error, a bad ``.npy`` header); each becomes the same one-line error.
    """
    try:
        z = np.load(path, allow_pickle=False)
    except OSError as exc:
        if not Path(path).is_file():
            raise OSError(f"{path}: cannot read ({exc.strerror or exc})") from None
        raise ValueError(f"{path}: not a readable .npz file ({_why(exc)})") from None
    except Exception as exc:  # numpy and zipfile raise many kinds for one broken file
        raise ValueError(f"{path}: not a readable .npz file ({_why(exc)})") from None
    if not isinstance(z, np.lib.npyio.NpzFile):
        raise ValueError(f"{path}: a single .npy array, not an .npz archive")
    try:
        with z:
            return {k: np.asarray(z[k]) for k in z.files}
    except Exception as exc:
        raise ValueError(f"{path}: not a readable .npz file ({_why(exc)})") from None


def _why(exc: BaseException) -> str:
    """An exception as one short line (library messages may span several)."""
    text = " ".join(f"{type(exc).__name__}: {exc}".split())
    return text if len(text) <= 200 else text[:197] + "..."
