"""Streams: hours of operation as consecutive missions, from one short ``[stream]`` table.

A scenario file with a ``[stream]`` table (instead of ``[[missions]]`` or ``[[faults]]``)
describes one continuous stream of operation: ``hours`` of missions of the ``[mission]``
table's ``duration_s``, one after another. Two things change over the stream:

- ``[[stream.drift]]``: a mission field that moves from one value to another across
  the stream (the pack ages, the tyres wear, the payload grows, the ground gets
  wetter). Drift is nominal: it is part of every mission, of its twin too, and never
  labelled;
- ``[[stream.faults]]``: fault tables as anywhere else, placed by their stream time
  ``at_h`` (hours from the stream's start) instead of ``start``. The same kind may
  come back many times (a recurrence), at other magnitudes and onset profiles.

:func:`expand_stream` turns the table into the plain ``[[missions]]`` document every
other part of faultbed reads (mission ``m0000``, ``m0001``, ...), so a stream is
generated, built into a dataset, replayed and exported like any multi-mission
scenario. Missions join at seams: a mission's window never reaches into the next, the
robot starts each mission afresh, and a fault must end inside the mission it starts
in. See docs/scenario-format.md ("Streams").

Examples
--------
>>> doc = {"mission": {"duration_s": 60.0}, "stream": {"hours": 0.05,
...        "drift": [{"field": "payload_kg", "from": [0, 0], "to": [10, 10]}],
...        "faults": [{"at_h": 0.02, "kind": "overload", "duration": 10.0,
...                    "parameters": {"mass_kg": 20.0}}]}}
>>> out = expand_stream(doc, origin=False)
>>> [m["name"] for m in out["missions"]], out["missions"][1]["faults"][0]["start"]
(['m0000', 'm0001', 'm0002'], 12.0)
>>> [m["mission"]["payload_kg"] for m in out["missions"]]
[[0.0, 0.0], [5.0, 5.0], [10.0, 10.0]]
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from faultbed.scenarios.mission import MissionSpec

__all__ = ["MAX_STREAM_MISSIONS", "STREAM_KEYS", "expand_stream"]

STREAM_KEYS = ("hours", "drift", "faults", "seed_stride")
_DRIFT_KEYS = ("field", "from", "to", "steps")
#: Bound on a stream's missions (100 hours of 36 s missions): the expansion holds them
#: all in memory, a few kB each.
MAX_STREAM_MISSIONS = 10_000
_EPS = 1e-6


def _number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _integer_fields() -> set[str]:
    """The mission fields that are counts (``terrain_bumps``): a drift of one rounds."""
    import dataclasses

    return {
        f.name
        for f in dataclasses.fields(MissionSpec)
        if "int" in str(f.type) and "float" not in str(f.type)
    }


def _drift_value(start: Any, end: Any, x: float, integer: bool) -> Any:
    if isinstance(start, list):
        return [float(a + (b - a) * x) for a, b in zip(start, end, strict=True)]
    v = start + (end - start) * x
    return round(v) if integer else float(v)


def _check_drift(entry: Any, j: int, base: Mapping[str, Any]) -> dict[str, Any]:
    loc = f"stream.drift[{j}]"
    if not isinstance(entry, dict):
        raise ValueError(f"{loc}: expected a table [[stream.drift]]")
    unknown = sorted(set(entry) - set(_DRIFT_KEYS))
    if unknown:
        raise ValueError(f"{loc}.{unknown[0]}: unknown key (known: {', '.join(_DRIFT_KEYS)})")
    for key in ("field", "from", "to"):
        if key not in entry:
            raise ValueError(f"{loc}.{key}: missing (a drift needs field, from and to)")
    name = entry["field"]
    if not isinstance(name, str) or name in ("duration_s", "waypoints"):
        raise ValueError(
            f"{loc}.field: expected a mission field other than duration_s and waypoints, "
            f"got {name!r}"
        )
    a, b = entry["from"], entry["to"]
    pair = isinstance(a, list)
    ok = (
        all(isinstance(v, list) and len(v) == 2 and all(_number(u) for u in v) for v in (a, b))
        if pair
        else _number(a) and _number(b)
    )
    if not ok:
        raise ValueError(
            f"{loc}: from and to must both be numbers or both [min, max] pairs, got {a!r} and {b!r}"
        )
    steps = entry.get("steps", 0)
    if isinstance(steps, bool) or not isinstance(steps, int) or not 0 <= steps <= 1000:
        raise ValueError(f"{loc}.steps: expected an integer in [0, 1000], got {steps!r}")
    # Both ends checked as mission values: the bounds are the mission field's own.
    for key, value in (("from", a), ("to", b)):
        MissionSpec.from_dict({**base, name: value}, source=f"{loc}.{key}")
    return {"field": name, "from": a, "to": b, "steps": steps}


def expand_stream(doc: Mapping[str, Any], origin: bool = True) -> dict[str, Any]:
    """The ``[[missions]]`` document of a scenario with a ``[stream]`` table.

    With ``origin``, each placed fault table carries ``_entry``, the index of the
    ``[[stream.faults]]`` entry it came from (the scenario parser names that entry in
    its errors and drops the key).

    Raises
    ------
    ValueError
        One line naming the key: a stream too short for the faults it places, a fault
        that crosses a seam, two occurrences of one kind that overlap, a drift outside
        its mission field's bounds, or a malformed table.
    """
    if "missions" in doc or "faults" in doc:
        raise ValueError(
            "stream: a file with [stream] places its faults in [[stream.faults]]; "
            "[[missions]] and top-level [[faults]] are not allowed beside it"
        )
    st = doc["stream"]
    if not isinstance(st, dict):
        raise ValueError("stream: expected a table [stream]")
    unknown = sorted(set(st) - set(STREAM_KEYS))
    if unknown:
        raise ValueError(f"stream.{unknown[0]}: unknown key (known: {', '.join(STREAM_KEYS)})")
    base = doc.get("mission", {})
    if not isinstance(base, dict):
        raise ValueError("mission: expected a table [mission]")
    spec = MissionSpec.from_dict(base, source="mission")
    hours = st.get("hours")
    if not _number(hours) or hours <= 0:
        raise ValueError(f"stream.hours: expected a positive number, got {hours!r}")
    mission_s = spec.duration_s
    n = round(hours * 3600.0 / mission_s)
    if n < 1 or abs(n * mission_s - hours * 3600.0) > _EPS * max(1.0, hours * 3600.0):
        raise ValueError(
            f"stream.hours: {hours:g} h is not a whole number of {mission_s:g} s missions "
            "([mission] duration_s)"
        )
    if n > MAX_STREAM_MISSIONS:
        raise ValueError(
            f"stream.hours: {n} missions of {mission_s:g} s; at most {MAX_STREAM_MISSIONS} "
            "(make the missions longer)"
        )
    stride = st.get("seed_stride", 1000)
    if isinstance(stride, bool) or not isinstance(stride, int) or not 1 <= stride <= 2**40:
        raise ValueError(f"stream.seed_stride: expected a positive integer, got {stride!r}")
    drifts = st.get("drift", [])
    if not isinstance(drifts, list):
        raise ValueError("stream.drift: expected an array of tables [[stream.drift]]")
    drifts = [_check_drift(e, j, base) for j, e in enumerate(drifts)]
    fields = [d["field"] for d in drifts]
    for f in fields:
        if fields.count(f) > 1:
            raise ValueError(f"stream.drift: {f!r} drifts twice (give each field one drift)")

    faults = st.get("faults", [])
    if not isinstance(faults, list):
        raise ValueError("stream.faults: expected an array of tables [[stream.faults]]")
    placed: list[list[dict[str, Any]]] = [[] for _ in range(n)]
    windows: dict[str, list[tuple[float, float, int]]] = {}
    counts: dict[str, int] = {}
    order: list[tuple[float, int, int, dict[str, Any]]] = []
    total_s = n * mission_s
    for i, entry in enumerate(faults):
        loc = f"stream.faults[{i}]"
        if not isinstance(entry, dict):
            raise ValueError(f"{loc}: expected a table [[stream.faults]]")
        if "start" in entry:
            raise ValueError(f"{loc}.start: a stream's fault starts at at_h (hours), not start")
        at_h, dur = entry.get("at_h"), entry.get("duration")
        if not _number(at_h) or at_h < 0:
            raise ValueError(f"{loc}.at_h: expected a number of hours >= 0, got {at_h!r}")
        if not _number(dur) or dur <= 0:
            raise ValueError(f"{loc}.duration: expected a positive number, got {dur!r}")
        t0 = float(at_h) * 3600.0
        if t0 + dur > total_s + _EPS:
            raise ValueError(
                f"{loc}.at_h: the occurrence at {at_h:g} h ({dur:g} s) ends after the "
                f"stream's {hours:g} h (stream.hours)"
            )
        k = int((t0 + _EPS) // mission_s)
        start = round(t0 - k * mission_s, 6)
        if start + dur > mission_s + _EPS:
            raise ValueError(
                f"{loc}.at_h: the occurrence at {at_h:g} h ({dur:g} s) crosses the seam "
                f"into mission {k + 1} at {(k + 1) * mission_s / 3600:g} h; a fault ends "
                f"inside its mission ({mission_s:g} s each)"
            )
        kind = entry.get("kind")
        if not isinstance(kind, str):
            raise ValueError(f"{loc}.kind: expected a string, got {kind!r}")
        for a, b, j in windows.get(kind, []):
            if t0 < b - _EPS and a < t0 + dur - _EPS:
                raise ValueError(
                    f"{loc}.at_h: this {kind} occurrence ({at_h:g} h) overlaps "
                    f"stream.faults[{j}] ({a / 3600:g} h); recurrences of a kind follow "
                    "one another"
                )
        windows.setdefault(kind, []).append((t0, t0 + dur, i))
        table = {key: v for key, v in entry.items() if key != "at_h"}
        table["start"] = start
        if origin:
            table["_entry"] = i
        order.append((t0, i, k, table))
    # Unnamed occurrences are numbered in stream order: overload-1 comes first.
    for _, _, k, table in sorted(order, key=lambda o: o[:2]):
        kind = table["kind"]
        counts[kind] = counts.get(kind, 0) + 1
        table.setdefault("name", f"{kind}-{counts[kind]}")
        placed[k].append(table)

    counts_ = _integer_fields()
    missions = []
    for k in range(n):
        x = k / (n - 1) if n > 1 else 0.0
        override: dict[str, Any] = {}
        for d in drifts:
            xs = x if not d["steps"] else min(d["steps"] - 1, math.floor(x * d["steps"]))
            if d["steps"]:
                xs = xs / (d["steps"] - 1) if d["steps"] > 1 else 0.0
            override[d["field"]] = _drift_value(d["from"], d["to"], xs, d["field"] in counts_)
        m: dict[str, Any] = {"name": f"m{k:04d}", "seed_offset": stride * k}
        if override:
            m["mission"] = override
        if placed[k]:
            m["faults"] = placed[k]
        missions.append(m)
    out = {key: v for key, v in doc.items() if key != "stream"}
    out["missions"] = missions
    return out
