"""Checks of plain values, with the one-line errors every layer gives for them.

A configuration field, a command-line option and a scenario value are refused the same
way: ``"<name>: expected <what>, got <value>"``, a :class:`ValueError` naming the field.
``bool`` is never taken for a number (``True`` is an ``int`` in Python, and a TOML
``true`` where a count belongs is a mistake). numpy scalars are numbers. This module
imports nothing of faultbed's, so every layer may use it.

Examples
--------
>>> check_int("count", 3, 1)
3
>>> check_int("count", 0, 1)
Traceback (most recent call last):
ValueError: count: expected an integer >= 1, got 0
>>> check_number("tau", float("nan"), 0.0, 1.0)
Traceback (most recent call last):
ValueError: tau: expected a number in [0.0, 1.0], got nan
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

__all__ = ["check_int", "check_number", "first_shared", "is_finite_number", "is_number"]


def is_number(value: Any) -> bool:
    """A real number (Python or numpy), not a ``bool``."""
    return isinstance(value, int | float | np.integer | np.floating) and not isinstance(
        value, bool | np.bool_
    )


def is_finite_number(value: Any) -> bool:
    """A real number that is neither NaN nor infinite."""
    return is_number(value) and math.isfinite(value)


def check_int(name: str, value: Any, low: int | None = None, high: int | None = None) -> int:
    """``value`` as an ``int`` if it is an integer in ``[low, high]``, else ``ValueError``."""
    ok = isinstance(value, int | np.integer) and not isinstance(value, bool | np.bool_)
    ok = ok and (low is None or value >= low) and (high is None or value <= high)
    if not ok:
        if low is not None and high is not None:
            what = f"an integer in [{low}, {high:,}]"
        elif low is not None:
            what = f"an integer >= {low}"
        elif high is not None:
            what = f"an integer <= {high:,}"
        else:
            what = "an integer"
        raise ValueError(f"{name}: expected {what}, got {value!r}")
    return int(value)


def check_number(
    name: str,
    value: Any,
    low: float = -math.inf,
    high: float = math.inf,
    *,
    low_open: bool = False,
    high_open: bool = False,
) -> float:
    """``value`` as a ``float`` if it is a finite number in the interval, else ``ValueError``.

    ``low_open`` / ``high_open`` exclude the bound itself: ``(0, 1]`` is
    ``check_number(name, v, 0, 1, low_open=True)``.
    """
    ok = is_finite_number(value)
    ok = ok and (value > low if low_open else value >= low)
    ok = ok and (value < high if high_open else value <= high)
    if not ok:
        lb, hb = "(" if low_open else "[", ")" if high_open else "]"
        if math.isinf(low) and math.isinf(high):
            what = "a finite number"
        else:
            what = f"a number in {lb}{low}, {high}{hb}"
        raise ValueError(f"{name}: expected {what}, got {value!r}")
    return float(value)


def first_shared(groups: Mapping[str, Iterable[Any]]) -> tuple[str, str, Any] | None:
    """The first two groups (in order) that share a value, and their smallest shared one.

    None when the groups are disjoint; splits of seeds are checked with it.

    Examples
    --------
    >>> first_shared({"train": [1, 2], "test": [3, 2]})
    ('train', 'test', 2)
    >>> first_shared({"train": [1], "test": [3]}) is None
    True
    """
    names = list(groups)
    sets = {n: set(groups[n]) for n in names}
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            both = sorted(sets[a] & sets[b])
            if both:
                return a, b, both[0]
    return None
