"""``faultbed inspect FILE``: a recording's metadata, channels with units, fault windows."""

from __future__ import annotations

import json
from pathlib import Path

import click
import numpy as np

from detector.cli.common import quiet_option


def describe(path: Path, as_json: bool = False) -> str:
    """The text ``inspect`` prints for the recording at ``path``.

    Raises ValueError / OSError naming the file when it is not a faultbed recording.
    """
    from scenarios.recording import Recording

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
        f"format     {meta.get('format')} v{meta.get('format_version')}, "
        f"faultbed {meta.get('package_version', '?')}",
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
    for f in faults:
        params = {
            k: v for k, v in f.items() if k not in ("name", "kind", "start", "end", "profile")
        }
        extra = ("  " + json.dumps(params, separators=(", ", "=")).strip("{}")) if params else ""
        profile = f.get("profile")
        profile = profile.get("kind", profile) if isinstance(profile, dict) else profile
        lines.append(
            f"  {f.get('name', '?')}  kind {f.get('kind', '?')}  "
            f"{_num(f.get('start'))} s -> {_num(f.get('end'))} s  profile {profile}{extra}"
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


_WINDOW_KEYS = ("name", "kind", "start", "end", "profile")


def _num(x) -> str:
    return f"{x:g}" if isinstance(x, int | float) else str(x)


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
