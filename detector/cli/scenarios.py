"""``faultbed scenarios``: list, show and validate scenario files; list fault kinds."""

from __future__ import annotations

from pathlib import Path

import click
from faultbed.detector.cli.common import quiet_option
from faultbed.detector.console import echo


@click.group("scenarios")
def command() -> None:
    """List, show or validate scenario files, and list the fault kinds."""


@command.command("list")
@quiet_option
def list_cmd(quiet: bool) -> None:
    """List the built-in scenarios: name, missions, duration, faults, description."""
    from faultbed.scenarios.schema import list_scenarios, load_scenario

    rows = []
    for name in list_scenarios():
        s = load_scenario(name)
        kinds = sorted({f.kind for m in s for f in m.faults})
        if len(kinds) > 3:
            kinds = [f"{len(kinds)} kinds"]
        total = sum(m.spec.duration_s for m in s)
        rows.append(
            (name, str(len(s.missions)), f"{total:g} s", ",".join(kinds) or "-", s.description)
        )
    if quiet:
        for row in rows:
            click.echo(row[0])
        return
    header = ("NAME", "MISSIONS", "DURATION", "FAULTS", "DESCRIPTION")
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(4)]
    for row in [header, *rows]:
        click.echo(
            "  ".join(c.ljust(w) for c, w in zip(row[:4], widths, strict=True)) + "  " + row[4]
        )


def describe(scenario) -> list[str]:
    """Human-readable lines: each mission, its spec highlights and its fault windows."""
    lines = [f"scenario {scenario.name}: {scenario.description}"]
    if scenario.path is not None:
        lines.append(f"  file: {scenario.path}")
    stream = scenario.raw.get("stream")
    if isinstance(stream, dict):
        lines.append(f"  stream: {stream['hours']:g} h, {len(scenario.missions)} missions")
        for d in stream.get("drift", []):
            staged = f" in {d['steps']} stages" if d.get("steps") else ""
            lines.append(f"    drift {d['field']}: {d['from']} -> {d['to']}{staged}")
    for m in scenario:
        title = m.name or "mission"
        lines.append(
            f"  {title}: {m.spec.duration_s:g} s, seed + {m.seed_offset}, {len(m.faults)} fault(s)"
        )
        for f in m.faults:
            w = f.window()
            target = f" on {w['target']}" if w["target"] else ""
            params = ", ".join(f"{k}={v}" for k, v in w["parameters"].items())
            lines.append(
                f"    {w['name']} ({w['kind']}{target}): {w['start']:g}..{w['end']:g} s, "
                f"{w['profile']}" + (f", {params}" if params else "")
            )
    return lines


@command.command("show")
@click.argument("name")
@click.option("--source", is_flag=True, help="Print the TOML file as written instead.")
@click.option(
    "--fault",
    "faults",
    multiple=True,
    metavar="KIND:K=V,...",
    help="Add a one-line fault (as `faultbed generate --fault`) and print the scenario "
    "file it makes.",
)
@quiet_option
def show_cmd(name: str, source: bool, faults: tuple[str, ...], quiet: bool) -> None:
    """Show a scenario (built-in NAME or a FILE): missions and fault windows.

    With --fault, print the TOML scenario file that NAME plus those faults make: save
    it, edit it, and generate from it."""
    from faultbed.scenarios.schema import load_scenario

    scenario = load_scenario(name)
    if faults:
        import tomli_w

        doc = scenario.with_faults(faults).raw
        click.echo(tomli_w.dumps(doc).rstrip("\n"))
        return
    if source:
        click.echo(Path(scenario.path).read_text(encoding="utf-8"), nl=False)
        return
    for line in describe(scenario):
        click.echo(line)


@command.command("validate")
@click.argument("files", nargs=-1, required=True, metavar="FILE...")
@quiet_option
def validate_cmd(files: tuple[str, ...], quiet: bool) -> None:
    """Check scenario files; the first invalid one stops with its error (exit 2)."""
    from faultbed.scenarios.schema import load_scenario

    for file in files:
        s = load_scenario(file if ("/" in file or file.endswith(".toml")) else f"./{file}")
        n_faults = sum(len(m.faults) for m in s)
        echo(f"{file}: ok ({len(s.missions)} mission(s), {n_faults} fault(s))", quiet=quiet)


@command.command("kinds")
@click.option("--verbose", "-v", is_flag=True, help="Also print each kind's signature text.")
@quiet_option
def kinds_cmd(verbose: bool, quiet: bool) -> None:
    """List the registered fault kinds with their parameters and units (names only if quiet)."""
    from faultbed.scenarios.faults import fault_kinds

    for kind, cls in fault_kinds().items():
        if quiet:
            click.echo(kind)
            continue
        target = f" target={cls.target_kind}" if cls.target_kind else ""
        click.echo(f"{kind}{target}: {cls.summary()}")
        required = set(cls.required())
        for key, spec in cls.declared().items():
            need = "required" if key in required else "optional"
            click.echo(f"    {key} [{spec.unit}] ({need}): {spec.doc}; {spec.expected()}")
        if verbose and cls.__doc__:
            body = cls.__doc__.split("Examples")[0].strip().splitlines()[1:]
            for line in body:
                click.echo(f"    {line.strip()}" if line.strip() else "")
