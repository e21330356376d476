"""Two ``results.json`` side by side, value by value: how far apart are two runs?

Used to state how closely another machine (other BLAS or torch kernels) reproduces a
run, and to check that a speed-up moved no figure beyond that tolerance. Timings,
provenance and kernel identity are expected to differ and are left out; every other
number is compared, and a key or string present on one side only is reported.

Run it as ``python -m faultbed.detector.evaluation.compare A.json B.json``.

Examples
--------
>>> a = {"vus_pr": 0.8401, "seconds": 700.0, "methods": {"n": 3, "x": [0.1, 0.5]}}
>>> b = {"vus_pr": 0.8399, "seconds": 650.0, "methods": {"n": 3, "x": [0.1, 0.25]}}
>>> d = compare_results(a, b)
>>> d.largest
('methods.x[1]', 0.25)
>>> d.n_compared, d.n_differing
(4, 2)
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["IGNORED_KEYS", "Differences", "compare_results"]

#: Keys whose values differ between any two runs (time, provenance, machine).
IGNORED_KEYS = frozenset({"seconds", "timings", "version", "commit", "kernels", "cache"})


@dataclass
class Differences:
    """What :func:`compare_results` found."""

    n_compared: int = 0
    n_differing: int = 0
    #: (path, |a - b|) of the largest numeric difference, ("", 0.0) when none
    largest: tuple[str, float] = ("", 0.0)
    #: paths whose values are not both numbers and not equal (strings, missing keys)
    mismatched: list[str] = field(default_factory=list)

    def summary(self) -> str:
        """One line for a terminal or a commit message."""
        path, diff = self.largest
        head = f"{self.n_compared} numbers compared, {self.n_differing} differ"
        if self.n_differing:
            head += f"; largest difference {diff:.3g} at {path}"
        if self.mismatched:
            head += f"; {len(self.mismatched)} other values differ (first: {self.mismatched[0]})"
        return head


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _walk(a: Any, b: Any, path: str, out: Differences) -> None:
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b), key=str):
            if k in IGNORED_KEYS:
                continue
            sub = f"{path}.{k}" if path else str(k)
            if k not in a or k not in b:
                out.mismatched.append(sub)
            else:
                _walk(a[k], b[k], sub, out)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            out.mismatched.append(f"{path} (length {len(a)} against {len(b)})")
        for i, (x, y) in enumerate(zip(a, b, strict=False)):
            _walk(x, y, f"{path}[{i}]", out)
    elif _is_number(a) and _is_number(b):
        out.n_compared += 1
        fa, fb = float(a), float(b)
        if math.isnan(fa) and math.isnan(fb):
            return
        if fa != fb:
            out.n_differing += 1
            d = abs(fa - fb) if math.isfinite(fa) and math.isfinite(fb) else math.inf
            if d > out.largest[1]:
                out.largest = (path, d)
    elif a != b:
        out.mismatched.append(path)


def compare_results(a: dict[str, Any], b: dict[str, Any]) -> Differences:
    """Every number of ``a`` against the same path of ``b``, keys in
    :data:`IGNORED_KEYS` left out at any depth.

    Parameters
    ----------
    a, b : dict
        Two parsed ``results.json`` (or any JSON-like trees).

    Returns
    -------
    Differences
        Counts, the largest absolute difference and where, and the paths whose
        non-numeric values differ or that one side lacks.
    """
    out = Differences()
    _walk(a, b, "", out)
    return out


def main(argv: list[str] | None = None) -> int:
    """``python -m faultbed.detector.evaluation.compare A.json B.json``."""
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 2:
        print("usage: python -m faultbed.detector.evaluation.compare A.json B.json")
        return 2
    trees = []
    for p in args:
        try:
            trees.append(json.loads(Path(p).read_text()))
        except (OSError, ValueError) as exc:
            print(f"error: {p}: {exc}", file=sys.stderr)
            return 2
    print(compare_results(*trees).summary())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
