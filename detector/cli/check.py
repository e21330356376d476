"""``faultbed check``: build (or reuse) a suite's dataset, evaluate methods on it, apply
gates; exit 1 with one line per failed gate (:mod:`faultbed.detector.evaluation.gates`)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click
from faultbed.detector.cli.common import quiet_option
from faultbed.detector.console import echo


def _dataset(suite: str, cache: Path, quiet: bool) -> Path:
    """A built dataset folder as given, or the suite's dataset built into ``cache``
    (content-addressed: a rerun verifies and reuses it)."""
    from faultbed.detector.pipeline.dataset import INFO, build_dataset, load_suite

    given = Path(suite)
    if given.is_dir() and (given / INFO).is_file():
        return given
    s = load_suite(suite)
    folder = cache / f"{s.name}-{s.fingerprint()[:12]}"
    rep = build_dataset(s, folder, say=lambda line: echo(line, quiet=quiet))
    echo(f"dataset {folder}: {rep.written} simulated, {rep.kept} kept", quiet=quiet)
    return folder


@click.command("check")
@click.argument("suite", metavar="SUITE|DATASET")
@click.option("--online", multiple=True, metavar="MODULE:CLASS", help="An online method.")
@click.option("--detector", "-d", "specs", multiple=True, metavar="MODULE:CLASS",
              help="An offline detector (fit/score/causal).")  # fmt: skip
@click.option(
    "--gates",
    "gate_file",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Thresholds (TOML [gates] table; docs/ci.md).",
)
@click.option(
    "--baseline",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="A stored leaderboard.json: no row's VUS-PR below its interval.",
)
@click.option("--junit", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Write the gates as JUnit XML here.")  # fmt: skip
@click.option(
    "--cache",
    type=click.Path(file_okay=False, path_type=Path),
    default=Path(".cache/faultbed-datasets"),
    show_default=True,
    help="Where a suite's dataset is built (reused while the suite is unchanged).",
)
@click.option("--out", "-o", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Folder for the leaderboard.")  # fmt: skip
@quiet_option
def command(
    suite: str,
    online: tuple[str, ...],
    specs: tuple[str, ...],
    gate_file: Path | None,
    baseline: Path | None,
    junit: Path | None,
    cache: Path,
    out: Path,
    quiet: bool,
) -> None:
    """Evaluate methods on SUITE (a built-in suite, a suite file, or a built dataset) and
    apply the gates; exit 1 with one line per failed gate."""
    from faultbed.detector.evaluation.gates import check_gates, load_gates, write_junit

    if not online and not specs:
        raise click.UsageError("give at least one --online or --detector")
    if gate_file is None and baseline is None:
        raise click.UsageError("give --gates FILE and/or --baseline leaderboard.json")
    gates = load_gates(gate_file) if gate_file is not None else []
    base = None
    if baseline is not None:
        try:
            base = json.loads(baseline.read_text("utf-8"))
        except OSError as exc:
            raise OSError(f"{baseline}: cannot read ({exc.strerror or exc})") from None
        except ValueError:
            raise ValueError(f"{baseline}: not a leaderboard.json") from None
        if not isinstance(base, dict) or not isinstance(base.get("rows"), list):
            raise ValueError(f"{baseline}: not a leaderboard.json (no rows)")
    folder = _dataset(suite, cache, quiet)
    results = []
    say = lambda line: echo(line, quiet=quiet)  # noqa: E731
    if online:
        from faultbed.detector.evaluation.online_eval import evaluate_online

        board = evaluate_online(folder, list(online), out=out / "online", say=say)
        results += check_gates(board.to_dict(), gates, base)
    if specs:
        from faultbed.detector.evaluation.evaluate import evaluate, load_detector

        board = evaluate(folder, [load_detector(s) for s in specs], out=out / "offline", say=say)
        results += check_gates(board.to_dict(), gates, base)
    if junit is not None:
        write_junit(results, junit)
    failed = [r for r in results if not r.passed]
    for r in failed:
        click.echo(f"faultbed check: FAILED {r.message}", err=True)
    echo(f"{len(results) - len(failed)} of {len(results)} gate(s) passed", quiet=quiet)
    if failed:
        sys.exit(1)
