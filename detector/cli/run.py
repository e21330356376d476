"""``faultbed run``: the whole pipeline on a preset or a config file, cached by content."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import click
from faultbed.detector.cli.common import quiet_option
from faultbed.detector.console import echo
from faultbed.detector.pipeline.config import PRESETS

from faultbed.files import ensure_writable_dir


@click.command(name="run")
@click.option(
    "--preset",
    type=click.Choice(PRESETS),
    default=None,
    help="A built-in configuration (default: default).",
)
@click.option(
    "--config",
    "config_file",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="A run configuration TOML file (see detector/pipeline/presets).",
)
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Output directory for the report (default: the config's [run] out).",
)
@click.option(
    "--cache",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Cache directory (default: the config's [run] cache).",
)
@click.option(
    "--seed", type=click.IntRange(min=0), default=None, help="Override the config's seed."
)
@quiet_option
def command(preset, config_file, out, cache, seed, quiet) -> None:
    """Run missions -> augment -> Teacher -> distill -> online replay -> report.

    Each stage's outputs are cached by the content of their inputs, so a rerun skips
    what is done. Ends by printing the results table and the report's path.
    """
    from faultbed.detector.pipeline.config import load_config
    from faultbed.detector.pipeline.run import Pipeline

    if preset and config_file:
        raise click.UsageError("give --preset or --config, not both")
    cfg = load_config(config_file or preset or "default")
    if seed is not None:
        cfg = dataclasses.replace(cfg, run=dataclasses.replace(cfg.run, seed=seed))
    out_dir = ensure_writable_dir(out or Path(cfg.run.out))
    cache_dir = ensure_writable_dir(cache or Path(cfg.run.cache))
    echo(f"faultbed run: {cfg.name} -> {out_dir} (cache {cache_dir})", quiet=quiet)
    pipe = Pipeline(
        cfg, out=out_dir, cache=cache_dir, say=lambda s: echo(s, quiet=quiet), progress=not quiet
    )
    report, results = pipe.run()
    click.echo(summary_table(results))
    click.echo(f"report: {report}")


def summary_table(results: dict) -> str:
    """The results printed at the end: per Teacher, the headline table and the claims."""
    from faultbed.detector.evaluation.report import claims_table, headline_table

    blocks = []
    for kind, res in results["teachers"].items():
        S = res["summary"]
        blocks.append(
            f"Teacher {kind}: {S['n_seeds']} test seeds, mean [95 % interval], "
            f"RLS variant {res['variant']} (chosen on validation), {results['seconds']:.0f} s"
        )
        blocks.append(headline_table(S))
        blocks.append(claims_table(S))
    return "\n".join(blocks)
