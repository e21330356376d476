"""The schema of a recording's ``faultbed`` metadata, checked on every read and write.

:func:`check_meta` walks the metadata document (already parsed from JSON) and raises
one ``ValueError`` naming the first key that breaks the schema, as
``"metadata key 'faults[1].start': expected a finite number, got 'soon'"``; the
reader prefixes the file name. Keys the schema does not know are kept and not
checked (a newer writer may add keys within the same version).

Version history (``format_version``):

- 1: HDOP read 99 without a GNSS fix; the channel list had no ``nan_when``.
- 2: no sentinel values: HDOP (like position, speed and course) is NaN without a
  fix and every channel that may be NaN says when (``nan_when``); every column also
  carries its unit and description in the Arrow field metadata.

See ``docs/recording-format.md`` for the whole file.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

FORMAT_NAME = "faultbed.recording"
FORMAT_VERSION = 2
OLDEST_VERSION = 1
MAX_RATE_HZ = 1e6  # a sample rate beyond it (or below its inverse) is not a recording's


def _show(value: Any) -> str:
    """A short repr for a message (a long list or document is cut)."""
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _number(v: Any) -> bool:
    if not isinstance(v, int | float) or isinstance(v, bool):
        return False
    try:  # JSON integers may be beyond float range: not a usable number either
        return math.isfinite(float(v))
    except OverflowError:
        return False


def _int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


class _Checker:
    def __init__(self) -> None:
        self.prefix = "metadata key"

    def fail(self, key: str, expected: str, value: Any) -> None:
        raise ValueError(f"{self.prefix} {key!r}: expected {expected}, got {_show(value)}")

    def check(self, doc: dict, key: str, ok: Callable[[Any], bool], expected: str) -> None:
        if key in doc and not ok(doc[key]):
            self.fail(key, expected, doc[key])

    def require(self, doc: dict, key: str, where: str = "") -> Any:
        if key not in doc:
            raise ValueError(f"{self.prefix} {where + key!r}: missing")
        return doc[key]


def check_meta(meta: Any) -> int:
    """Check a metadata document against the schema; return its format version.

    Raises
    ------
    ValueError
        One line naming the first offending key and what was expected there, or the
        version when it is unknown (newer than this faultbed, or not a version).

    Examples
    --------
    >>> check_meta({"format": FORMAT_NAME, "format_version": 2, "sample_rate_hz": 50.0,
    ...             "channels": [{"name": "cmd.v", "unit": "m/s"}], "faults": []})
    2
    >>> check_meta({"format": FORMAT_NAME, "format_version": 2, "sample_rate_hz": None,
    ...             "channels": []})
    Traceback (most recent call last):
    ...
    ValueError: metadata key 'sample_rate_hz': expected a rate in [1e-06, 1e+06] Hz, got None
    """
    c = _Checker()
    if not isinstance(meta, dict):
        raise ValueError(f"metadata: expected a JSON object, got {type(meta).__name__}")
    if meta.get("format") != FORMAT_NAME:
        raise ValueError(
            f"not a faultbed recording (metadata format {_show(meta.get('format'))}, "
            f"expected {FORMAT_NAME!r})"
        )
    version = c.require(meta, "format_version")
    if not _int(version) or version < OLDEST_VERSION:
        c.fail("format_version", f"an integer >= {OLDEST_VERSION}", version)
    if version > FORMAT_VERSION:
        raise ValueError(
            f"recording format version {_show(version)} is newer than this faultbed reads "
            f"({OLDEST_VERSION}..{FORMAT_VERSION}); upgrade faultbed to read it"
        )
    rate = c.require(meta, "sample_rate_hz")
    if not (_number(rate) and 1.0 / MAX_RATE_HZ <= rate <= MAX_RATE_HZ):
        c.fail("sample_rate_hz", f"a rate in [{1 / MAX_RATE_HZ:g}, {MAX_RATE_HZ:g}] Hz", rate)
    c.check(meta, "package_version", lambda v: isinstance(v, str), "a string")
    c.check(meta, "seed", lambda v: _int(v) and v >= 0, "a non-negative integer")
    c.check(meta, "duration_s", lambda v: _number(v) and v >= 0, "a non-negative number")
    for key in ("scenario", "mission", "robot", "start", "waypoints"):
        c.check(meta, key, lambda v: isinstance(v, dict), "a JSON object")
    c.check(meta, "pedestrians", lambda v: isinstance(v, list), "a list")
    if isinstance(meta.get("waypoints"), dict):
        wp = meta["waypoints"]
        for key in ("reached", "total"):
            if key in wp and not (_int(wp[key]) and wp[key] >= 0):
                c.fail(f"waypoints.{key}", "a non-negative integer", wp[key])

    chans = c.require(meta, "channels")
    if not isinstance(chans, list):
        c.fail("channels", "a list of channel entries", chans)
    seen: set[str] = set()
    for i, ch in enumerate(chans):
        key = f"channels[{i}]"
        if not isinstance(ch, dict):
            c.fail(key, "a JSON object with a 'name'", ch)
        name = c.require(ch, "name", f"{key}.")
        if not (isinstance(name, str) and name):
            c.fail(f"{key}.name", "a non-empty string", name)
        if name in seen or name in ("t", "label", "fault"):
            c.fail(f"{key}.name", "a unique channel name", name)
        seen.add(name)
        for field in ("unit", "description", "nan_when"):
            if field in ch and not isinstance(ch[field], str):
                c.fail(f"{key}.{field}", "a string", ch[field])
        if "may_be_nan" in ch and not isinstance(ch["may_be_nan"], bool):
            c.fail(f"{key}.may_be_nan", "true or false", ch["may_be_nan"])

    faults = meta.get("faults", [])
    if not isinstance(faults, list):
        c.fail("faults", "a list of fault windows", faults)
    for i, f in enumerate(faults):
        key = f"faults[{i}]"
        if not isinstance(f, dict):
            c.fail(key, "a fault window (an object with name, kind, start, end)", f)
        for field in ("name", "kind"):
            v = c.require(f, field, f"{key}.")
            if not (isinstance(v, str) and v):
                c.fail(f"{key}.{field}", "a non-empty string", v)
        start = c.require(f, "start", f"{key}.")
        if not (_number(start) and start >= 0):
            c.fail(f"{key}.start", "a finite number >= 0", start)
        end = c.require(f, "end", f"{key}.")
        if not (_number(end) and end >= start):
            c.fail(f"{key}.end", f"a finite number >= start ({start:g})", end)
        if "profile" in f and not isinstance(f["profile"], str | dict):
            c.fail(f"{key}.profile", "a profile name", f["profile"])
        if "target" in f and not (f["target"] is None or isinstance(f["target"], str)):
            c.fail(f"{key}.target", "a string or null", f["target"])
        if "parameters" in f and not isinstance(f["parameters"], dict):
            c.fail(f"{key}.parameters", "a JSON object", f["parameters"])
    return version


# Version 1 -> 2: the only change in the data is HDOP's sentinel.
V1_HDOP_SENTINEL = 99.0
NO_FIX = "no GNSS fix (gnss.fix == 0)"


def upgrade_v1(meta: dict, channels: list[str], data: Any) -> dict:
    """Bring a version-1 recording to version 2 in memory (``data`` changed in place).

    The rule: version 1 wrote HDOP 99 where there was no fix; version 2 writes NaN
    there. So ``gnss.hdop`` becomes NaN wherever ``gnss.fix`` is 0, and its channel
    entry gains ``may_be_nan``; every GNSS channel that may be NaN gains ``nan_when``.
    Everything else is unchanged. The returned metadata says ``format_version`` 2 and
    ``converted_from_version`` 1.
    """
    import numpy as np

    out = dict(meta)
    if "gnss.hdop" in channels and "gnss.fix" in channels:
        h, f = channels.index("gnss.hdop"), channels.index("gnss.fix")
        data[data[:, f] == 0, h] = np.nan
    specs = []
    for spec in out["channels"]:
        name = spec.get("name", "")
        if name == "gnss.hdop":
            desc = str(spec.get("description", "")).replace(" (99 without fix)", "")
            spec = {**spec, "description": desc, "may_be_nan": True}
        if spec.get("may_be_nan") and not spec.get("nan_when") and name.startswith("gnss."):
            spec = {**spec, "nan_when": NO_FIX}
        specs.append(spec)
    out["channels"] = specs
    out["format_version"] = FORMAT_VERSION
    out["converted_from_version"] = 1
    return out
