"""The Teacher contract check, in the manner of river's ``check_estimator``.

:func:`check_teacher` fits, scores, saves and loads a Teacher class the way the
pipeline does and raises one ``AssertionError`` naming the first broken rule. The
tests run it over every registered kind; a user runs it on their own class before
registering it (docs/teachers.md, "Adding a Teacher kind").

Examples
--------
>>> from faultbed.models.teacher.pca import PCATeacher
>>> check_teacher(PCATeacher, window=8)
"""

from __future__ import annotations

import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["check_teacher", "synthetic_series"]


def synthetic_series(seed: int, n: int = 3, T: int = 600, C: int = 4) -> list[np.ndarray]:
    """``n`` nominal-looking (T, C) series: sines of different periods plus noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(T)[:, None]
    return [
        np.sin(t / (6.0 + np.arange(C)) + rng.uniform(0, 6.28, C)) + 0.1 * rng.normal(size=(T, C))
        for _ in range(n)
    ]


def _scores(where: str, teacher: Any, x: np.ndarray) -> np.ndarray:
    s = teacher.score(x)
    if not isinstance(s, np.ndarray) or s.shape != (x.shape[0],) or s.dtype != np.float64:
        got = (getattr(s, "shape", None), getattr(s, "dtype", type(s).__name__))
        raise AssertionError(
            f"{where}: score() of a ({x.shape[0]}, {x.shape[1]}) series must be a "
            f"({x.shape[0]},) float64 array, got shape and dtype {got}"
        )
    if not np.all(np.isfinite(s)):
        raise AssertionError(f"{where}: score() returned {int((~np.isfinite(s)).sum())} non-finite")
    return s


def check_teacher(
    cls: type,
    *,
    channels: Sequence[str] | None = None,
    series: Sequence[np.ndarray] | None = None,
    test: np.ndarray | None = None,
    **options: Any,
) -> None:
    """Check that a Teacher class keeps the contract the pipeline relies on.

    ``cls(channels, **options)`` is fitted on ``series`` (nominal (T, C) arrays; by
    default :func:`synthetic_series` on four channels) and scores ``test`` (default:
    another synthetic series). It must:

    1. say its ``kind`` (a string) and a ``min_length`` >= 1;
    2. return itself from ``fit(series, seed=0)``;
    3. score a series, and one of exactly ``min_length`` steps, with one finite
       float64 per step;
    4. give the same scores when fitted again from the same seed (a second instance);
    5. give the same scores after ``save(dir)`` and ``cls.load(dir)``;
    6. refuse, with ``ValueError``, a series with another number of channels, and a
       folder with nothing saved in it (``ValueError`` or ``OSError``).

    Raises
    ------
    AssertionError
        Naming the rule broken (one line).
    """
    from faultbed.models.teacher.registry import TEACHERS

    where = TEACHERS.assert_class(cls)
    kind = getattr(cls, "kind", None)
    if series is None:
        series = synthetic_series(0)
    series = [np.asarray(x, dtype=np.float64) for x in series]
    n_ch = series[0].shape[1]
    channels = tuple(channels) if channels is not None else tuple(f"ch{i}" for i in range(n_ch))
    test = synthetic_series(1, n=1, T=series[0].shape[0], C=n_ch)[0] if test is None else test
    if not isinstance(kind, str) or not kind:
        raise AssertionError(f"{where}: the class must have a kind (a non-empty string)")

    a = cls(channels, **options)
    if a.fit(series, seed=0) is not a:
        raise AssertionError(f"{where}: fit() must return the Teacher itself")
    m = a.min_length
    if not isinstance(m, int | np.integer) or m < 1:
        raise AssertionError(f"{where}: min_length must be an integer >= 1, got {m!r}")
    ref = _scores(where, a, test)
    _scores(where, a, test[: int(m)])
    b = cls(channels, **options).fit(series, seed=0)
    if not np.array_equal(_scores(where, b, test), ref):
        raise AssertionError(f"{where}: two fits from the same seed score differently")
    with tempfile.TemporaryDirectory(prefix="faultbed-check-") as tmp:
        saved, empty = Path(tmp) / "saved", Path(tmp) / "empty"
        saved.mkdir()
        empty.mkdir()
        a.save(saved)
        loaded = cls.load(saved)
        if not np.array_equal(_scores(where, loaded, test), ref):
            raise AssertionError(f"{where}: the Teacher loaded from save() scores differently")
        try:
            cls.load(empty)
        except (ValueError, OSError):
            pass
        else:
            raise AssertionError(f"{where}: load() of an empty folder must raise")
    wrong = np.concatenate([test, test[:, :1]], axis=1)
    try:
        a.score(wrong)
    except ValueError:
        pass
    else:
        raise AssertionError(
            f"{where}: score() of a series with {n_ch + 1} channels instead of {n_ch} must "
            "raise ValueError"
        )
