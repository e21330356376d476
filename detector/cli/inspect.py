"""``faultbed inspect FILE``: a recording's metadata, channels with units, fault windows."""

from __future__ import annotations

import json
from pathlib import Path

import click
import numpy as np
from faultbed.detector.cli.common import quiet_option


def describe(path: Path, as_json: bool = False) -> str:
    """The text ``inspect`` prints for the recording at ``path``.

    Raises ValueError / OSError naming the file when it is not a faultbed recording.
    """
    from faultbed.scenarios.recording import Recording
    from faultbed.scenarios.truth import read_truth

    rec = Recording.read(path)
    meta = rec.meta
    if as_json:
        return json.dumps(meta, indent=2)
    n = rec.n_samples
    rate = rec.sample_rate_hz
    wp = meta.get("waypoints", {})
    start = meta.get("start", {})
    scenario = meta.get("scenario", {})
    name = scenario.get("name", "-") if isinstance(scenario, dict) else "-"
    lines = [
        f"recording  {path}",
        f"format     {meta.get('format')} v{meta.get('format_version')}"
        + (
            f" (converted from v{meta['converted_from_version']} on read)"
            if meta.get("converted_from_version")
            else ""
        )
        + f", faultbed {meta.get('package_version', '?')}",
        f"scenario   {name}   seed {meta.get('seed', '?')}",
        f"samples    {n} at {rate:g} Hz ({n / rate:.2f} s)",
        f"labelled   {int(rec.label.sum())} samples faulty ({100.0 * rec.label.mean():.1f} %)"
        if n
        else "labelled   0 samples",
    ]
    if wp:
        lines.append(f"waypoints  {wp.get('reached', '?')} of {wp.get('total', '?')} reached")
    if start:
        lines.append(
            "start      "
            + ", ".join(
                f"{k} {v:.3g}" if isinstance(v, float) else f"{k} {v}" for k, v in start.items()
            )
        )
    peds = meta.get("pedestrians")
    if isinstance(peds, list):
        lines.append(f"pedestrians {len(peds)} encounters")
    faults = rec.fault_windows
    lines.append("")
    lines.append(f"fault windows ({len(faults)})")
    if not faults:
        lines.append("  none (nominal mission)")
    else:
        lines += ["  " + row for row in fault_table(faults)]
    truth = read_truth(path)
    if truth is not None:
        lines.append("")
        lines.append(
            f"ground truth (from the twin {truth.get('twin', '?')}): observable "
            f"{truth['observable_steps']} of {truth['labelled_steps']} labelled samples"
        )
        for w in truth["windows"]:
            top = ", ".join(w["affected"][:6]) or "none"
            more = len(w["affected"]) - 6
            lines.append(
                f"  {w['name']}: {len(w['affected'])} channel(s) affected, "
                f"observable {100.0 * w['observable_share']:.0f} %: {top}"
                + (f" (+{more} more)" if more > 0 else "")
            )
    lines.append("")
    lines.append(f"channels ({len(rec.channels)})")
    width = max((len(c) for c in rec.channels), default=4)
    lines.append(
        f"  {'name':<{width}}  {'unit':<6} {'min':>10} {'max':>10} {'NaN':>6}  description"
    )
    for spec, col in zip(rec.channel_specs(), rec.data.T, strict=True):
        finite = col[np.isfinite(col)]
        lo = f"{finite.min():10.4g}" if finite.size else f"{'-':>10}"
        hi = f"{finite.max():10.4g}" if finite.size else f"{'-':>10}"
        nan = int(np.isnan(col).sum())
        lines.append(
            f"  {spec['name']:<{width}}  {spec.get('unit', ''):<6} {lo} {hi} {nan:>6}  "
            f"{spec.get('description', '')}"
        )
    return "\n".join(lines)


_WINDOW_KEYS = ("name", "kind", "start", "end", "profile", "target", "parameters")


def fault_table(faults: list[dict]) -> list[str]:
    """Fault windows as aligned text rows: a header, then one row per window.

    Parameters print as ``key=value`` pairs (vectors as ``[a, b, c]``), together
    with any key a window has beyond the standard ones.

    Examples
    --------
    >>> rows = fault_table([{"name": "jam", "kind": "gnss_jamming", "start": 15.0,
    ...                      "end": 40.0, "profile": "ramp", "target": None,
    ...                      "parameters": {"suppression_db": 30.0, "ramp_s": 5}}])
    >>> print("\\n".join(r.rstrip() for r in rows))
    name  kind          start s  end s  profile  target  parameters
    jam   gnss_jamming       15     40  ramp     -       suppression_db=30, ramp_s=5
    """
    header = ("name", "kind", "start s", "end s", "profile", "target", "parameters")
    rows = []
    for f in faults:
        profile = f.get("profile", "-")
        if isinstance(profile, dict):
            profile = profile.get("kind", profile.get("name", "-"))
        params = dict(f.get("parameters") or {})
        params.update({k: v for k, v in f.items() if k not in _WINDOW_KEYS})
        rows.append(
            (
                str(f.get("name", "?")),
                str(f.get("kind", "?")),
                _num(f.get("start")),
                _num(f.get("end")),
                _value(profile),
                "-" if f.get("target") is None else _value(f.get("target")),
                ", ".join(f"{k}={_value(v)}" for k, v in params.items()) or "-",
            )
        )
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    right = {2, 3}  # numbers align right

    def fmt(r: tuple[str, ...]) -> str:
        cells = [
            c.rjust(w) if i in right else c.ljust(w)
            for i, (c, w) in enumerate(zip(r, widths, strict=True))
        ]
        return "  ".join(cells).rstrip()

    return [fmt(header), *(fmt(r) for r in rows)]


def _num(x) -> str:
    return f"{x:g}" if isinstance(x, int | float) and not isinstance(x, bool) else str(x)


def _value(v) -> str:
    """A parameter value as plain text: numbers with %g, lists in brackets."""
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k}={_value(x)}" for k, x in v.items()) + "}"
    if isinstance(v, bool) or v is None:
        return str(v).lower() if v is not None else "-"
    return _num(v)


@click.command("inspect")
@click.argument("file", type=click.Path(path_type=Path, dir_okay=False))
@click.option("--json", "as_json", is_flag=True, help="Print the metadata as JSON only.")
@quiet_option
def command(file: Path, as_json: bool, quiet: bool) -> None:
    """Print FILE's metadata, channels with units and ranges, and fault windows.

    FILE must be a faultbed recording (Parquet with faultbed metadata); anything else
    is refused with a one-line error.
    """
    text = describe(file, as_json=as_json)
    if quiet and not as_json:
        text = text.splitlines()[0]
    click.echo(text)
