"""Gates for CI: a leaderboard's figures against thresholds or a stored baseline.

A gate file (TOML) names figures and bounds; every method row of the leaderboard (not
the constant score, not the random-at-equal-answers rows) must meet each::

    [gates]
    vus_pr = { min = 0.6 }                # the mean over test seeds
    "vus_pr.lo" = { min = 0.4 }           # the 95 % interval's lower end
    false_alarms_per_h = { max = 500 }
    question_lift = { min = 1.0 }

A figure is one of :data:`FIGURES`, optionally with ``.mean`` (the default), ``.lo``
or ``.hi``. A baseline is a ``leaderboard.json`` written earlier (on any machine): a
row of the same name must keep its VUS-PR mean at or above the baseline's interval
lower end, so a gate compares with an interval, never an exact value, and a baseline
made on one machine holds on another (README, "Reproducing the figures").

:func:`write_junit` writes the results as JUnit XML, one test case per (row, gate),
which CI systems display.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["FIGURES", "Gate", "GateResult", "check_gates", "load_gates", "write_junit"]

#: The figures a gate may name (higher is better for all but the last three).
FIGURES = (
    "vus_pr",
    "twin_vus_pr",
    "mission_mean",
    "detected",
    "question_lift",
    "onset_coverage",
    "answered",
    "asked",
    "twin_asked",
    "delay_s",
    "false_alarms_per_h",
)
_STATS = ("mean", "lo", "hi")


@dataclass(frozen=True)
class Gate:
    """One bound on one figure: ``figure.stat >= min`` and/or ``<= max``."""

    figure: str
    stat: str
    min: float | None = None
    max: float | None = None

    @property
    def key(self) -> str:
        """The gate's name as the file writes it."""
        return self.figure if self.stat == "mean" else f"{self.figure}.{self.stat}"

    def describe(self) -> str:
        """The bound in words (``vus_pr >= 0.6``)."""
        parts = []
        if self.min is not None:
            parts.append(f">= {self.min:g}")
        if self.max is not None:
            parts.append(f"<= {self.max:g}")
        return f"{self.key} {' and '.join(parts)}"


@dataclass(frozen=True)
class GateResult:
    """A gate applied to one leaderboard row."""

    row: str
    gate: str
    value: float
    passed: bool
    message: str


def load_gates(path: str | Path) -> list[Gate]:
    """Read a gate file (module notes).

    Raises
    ------
    OSError
        The file does not exist.
    ValueError
        One line naming the file and key: not TOML, no ``[gates]`` table, an unknown
        figure or statistic, a bound that is not a finite number, no bound at all.
    """
    path = Path(path)
    if not path.is_file():
        raise OSError(f"{path}: no such gate file")
    try:
        doc = tomllib.loads(path.read_text("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not valid TOML ({exc})") from None
    unknown = sorted(set(doc) - {"gates"})
    if unknown:
        raise ValueError(f"{path}: unknown table or key {unknown[0]!r} (expected [gates])")
    table = doc.get("gates")
    if not isinstance(table, dict) or not table:
        raise ValueError(f"{path}: expected a [gates] table with at least one figure")
    gates = []
    for key, bound in table.items():
        figure, _, stat = key.partition(".")
        stat = stat or "mean"
        if figure not in FIGURES:
            raise ValueError(
                f"{path}: [gates] {key}: unknown figure {figure!r} (expected one of "
                f"{', '.join(FIGURES)})"
            )
        if stat not in _STATS:
            raise ValueError(f"{path}: [gates] {key}: expected .mean, .lo or .hi, got .{stat}")
        if not isinstance(bound, dict) or not bound or set(bound) - {"min", "max"}:
            raise ValueError(f"{path}: [gates] {key}: expected {{ min = x }} and/or {{ max = y }}")
        for b, v in bound.items():
            ok = isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
            if not ok:
                raise ValueError(f"{path}: [gates] {key}.{b}: expected a finite number, got {v!r}")
        gates.append(Gate(figure, stat, bound.get("min"), bound.get("max")))
    return gates


def _rows(board: Mapping[str, Any]) -> list[Mapping[str, Any]]:
    return [
        r
        for r in board["rows"]
        if not r.get("constant") and not str(r["name"]).endswith(", random at equal answers")
    ]


def check_gates(
    board: Mapping[str, Any],
    gates: Sequence[Gate],
    baseline: Mapping[str, Any] | None = None,
) -> list[GateResult]:
    """Every gate (and the baseline's, if given) on every method row of ``board``
    (a leaderboard's ``to_dict()`` or its ``leaderboard.json``)."""
    out = []
    for r in _rows(board):
        for g in gates:
            v = r.get(g.figure, {}).get(g.stat) if isinstance(r.get(g.figure), dict) else None
            value = float("nan") if v is None else float(v)
            ok = math.isfinite(value)
            ok = ok and (g.min is None or value >= g.min) and (g.max is None or value <= g.max)
            msg = f"{r['name']}: {g.key} = {value:.4g}, expected {g.describe().split(' ', 1)[1]}"
            out.append(GateResult(r["name"], g.key, value, ok, msg))
        if baseline is not None:
            base = {b["name"]: b for b in baseline.get("rows", [])}
            b = base.get(r["name"])
            if b is None:
                out.append(
                    GateResult(
                        r["name"],
                        "baseline",
                        float("nan"),
                        False,
                        f"{r['name']}: no row of that name in the baseline",
                    )
                )
                continue
            lo = b["vus_pr"].get("lo")
            lo = b["vus_pr"]["mean"] if lo is None else lo
            value = r["vus_pr"]["mean"]
            ok = value is not None and lo is not None and value >= lo
            out.append(
                GateResult(
                    r["name"],
                    "baseline",
                    float("nan") if value is None else float(value),
                    bool(ok),
                    f"{r['name']}: VUS-PR {value:.4g} below the baseline's interval "
                    f"(lower end {lo:.4g})"
                    if not ok
                    else f"{r['name']}: VUS-PR {value:.4g} within the baseline (>= {lo:.4g})",
                )
            )
    return out


def write_junit(results: Sequence[GateResult], path: str | Path, suite: str = "faultbed") -> Path:
    """JUnit XML of ``results``: one test case per (row, gate), failures with a message."""
    import xml.etree.ElementTree as ET

    from faultbed.files import write_bytes

    failures = sum(not r.passed for r in results)
    root = ET.Element(
        "testsuite", name=suite, tests=str(len(results)), failures=str(failures), errors="0"
    )
    for r in results:
        case = ET.SubElement(root, "testcase", classname=f"{suite}.{r.row}", name=r.gate)
        if not r.passed:
            ET.SubElement(case, "failure", message=r.message).text = r.message
    data = ET.tostring(root, encoding="utf-8", xml_declaration=True)
    return write_bytes(Path(path), data)
