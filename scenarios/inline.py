"""One-line faults: ``KIND:key=value,...`` as ``faultbed generate --fault`` takes them.

A one-line fault is the same ``[[faults]]`` table a scenario file holds, written on one
line the way PX4's ``failure`` command or ArduPilot's ``SIM_*`` parameters are::

    overload:start=60,duration=30,mass_kg=25
    gnss_jamming:start=90,duration=40,profile=ramp,ramp_s=10,suppression_db=30
    overload:start=10,duration=5,mass_kg=20,com_offset_m=[0.1, 0, 0]
    bearing_drag:start=5,duration=20,target=fl,drag_nms=0.5

The kind comes first, then ``:`` and comma-separated ``key=value`` pairs. The keys of
the fault table itself (``start``, ``duration``, ``profile``, ``ramp_s``, ``period_s``,
``duty``, ``target``, ``name``) stay at the top; every other key is one of the kind's
parameters (``faultbed scenarios kinds`` lists them, with units). A value is read as a
TOML value (a number, ``true`` / ``false``, a list in brackets, a quoted string), and
as a plain string otherwise (``profile=ramp``, ``target=imu.gyro.*``). Commas inside
brackets or quotes do not split pairs. The entry is then checked by the scenario
schema, exactly as a file's would be (:meth:`Scenario.with_faults
<faultbed.scenarios.schema.Scenario.with_faults>`), and every error is one line that
names the ``--fault`` text and the key.

Examples
--------
>>> parse_fault_line("overload:start=60,duration=30,mass_kg=25")
{'kind': 'overload', 'start': 60, 'duration': 30, 'parameters': {'mass_kg': 25}}
>>> parse_fault_line("imu_drift:start=1,duration=2,gyro_bias_rad_s=[0, 0, 0.02]")["parameters"]
{'gyro_bias_rad_s': [0, 0, 0.02]}
"""

from __future__ import annotations

import re
import tomllib
from typing import Any

__all__ = ["TABLE_KEYS", "parse_fault_line"]

#: Keys of a ``[[faults]]`` table that are not the kind's parameters.
TABLE_KEYS = ("start", "duration", "profile", "ramp_s", "period_s", "duty", "target", "name")
_KIND = re.compile(r"[a-z][a-z0-9_]*\Z")
_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


def _split(body: str, where: str) -> list[str]:
    """Split on the commas outside brackets and quotes."""
    parts, depth, quote, cur = [], 0, "", []
    for ch in body:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch == "[":
            depth += 1
        elif ch == "]":
            depth -= 1
            if depth < 0:
                raise ValueError(f"{where}: a ']' without its '['")
        elif ch == "," and depth == 0:
            parts.append("".join(cur))
            cur = []
            continue
        cur.append(ch)
    if depth or quote:
        raise ValueError(f"{where}: an unclosed {'quote' if quote else '['}")
    parts.append("".join(cur))
    return parts


def _value(text: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text  # a plain word: a profile, a wheel, a channel or glob


def parse_fault_line(text: str) -> dict[str, Any]:
    """A one-line fault as the ``[[faults]]`` table of a scenario file (unchecked values).

    Raises
    ------
    ValueError
        One line naming the text: no kind, a malformed pair, an empty value, a key
        given twice.
    """
    where = f"--fault {text!r}"
    if not isinstance(text, str) or not text.strip():
        raise ValueError(f"{where}: expected KIND:key=value,... (see docs/scenario-format.md)")
    kind, sep, body = text.strip().partition(":")
    kind = kind.strip()
    if not _KIND.match(kind):
        raise ValueError(
            f"{where}: expected a fault kind before ':' (`faultbed scenarios kinds`), got {kind!r}"
        )
    entry: dict[str, Any] = {"kind": kind}
    params: dict[str, Any] = {}
    seen: set[str] = set()
    for pair in _split(body, where) if sep and body.strip() else []:
        key, eq, raw = pair.partition("=")
        key, raw = key.strip(), raw.strip()
        if not eq:
            raise ValueError(f"{where}: expected key=value, got {pair.strip()!r}")
        if not _KEY.match(key):
            raise ValueError(f"{where}: {key!r} is not a key name")
        if not raw:
            raise ValueError(f"{where}: {key}: no value after '='")
        if key in seen:
            raise ValueError(f"{where}: {key}: given twice")
        if key in ("kind", "parameters"):
            raise ValueError(f"{where}: {key}: not a key of a one-line fault")
        seen.add(key)
        (entry if key in TABLE_KEYS else params)[key] = _value(raw)
    if params:
        entry["parameters"] = params
    return entry
