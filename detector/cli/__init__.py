"""The ``faultbed`` command line.

Each verb lives in its own module under ``detector/cli`` and is imported only when it
is called, so ``faultbed --help`` stays fast and a verb's heavy imports (MuJoCo,
numba, torch) are paid only by the verb that needs them.
"""

from __future__ import annotations

import importlib
import os
import signal
import sys

import click
from faultbed.models.extras import MissingExtra

# verb -> (module, one-line help shown by `faultbed --help`)
VERBS: dict[str, tuple[str, str]] = {
    "generate": (
        "faultbed.detector.cli.generate",
        "Simulate missions and write one recording each.",
    ),
    "scenarios": ("faultbed.detector.cli.scenarios", "List, show or validate scenario files."),
    "inspect": (
        "faultbed.detector.cli.inspect",
        "Print a recording's metadata, channels and faults.",
    ),
    "plot": (
        "faultbed.detector.cli.plot",
        "Plot a recording's channels with fault windows shaded.",
    ),
    "teacher": ("faultbed.detector.cli.teacher", "Fit a Teacher or score recordings with one."),
    "distill": ("faultbed.detector.cli.distill", "Augment, pseudo-label and fit the Student."),
    "online": ("faultbed.detector.cli.online", "Replay recordings through the online Student."),
    "run": ("faultbed.detector.cli.run", "Run the whole pipeline on a preset or a config file."),
    "bench": ("faultbed.detector.cli.bench", "Measure speed and memory; write BENCHMARKS.md."),
    "export": (
        "faultbed.detector.cli.export",
        "Export recordings (ROS 2 bag, CSV), a Student or results.",
    ),
    "dataset": (
        "faultbed.detector.cli.dataset",
        "Build a train/validation/test dataset from a suite.",
    ),
    "eval": ("faultbed.detector.cli.eval", "Benchmark any detector (or scores) on a dataset."),
    "explain": (
        "faultbed.detector.cli.explain",
        "Which channels drive a Student's score; scored against a twin's truth.",
    ),
    "check": ("faultbed.detector.cli.check", "Gate a method on a suite for CI (exit 1 on a miss)."),
}


class LazyGroup(click.Group):
    """A click group whose sub-commands are imported on first use."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return list(VERBS)

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        if name not in VERBS:
            return None
        module = importlib.import_module(VERBS[name][0])
        return module.command

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        # Help text comes from the table so that `--help` imports no verb module.
        with formatter.section("Commands"):
            formatter.write_dl([(name, text) for name, (_, text) in VERBS.items()])


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="faultbed")
def cli() -> None:
    """faultbed: fault-injection missions for a simulated wheeled robot, and the
    online Teacher-Student fault detector trained and tested on them."""


def main(argv: list[str] | None = None) -> None:
    """Entry point: run the CLI, turning expected errors into one line and exit 2.

    Library code raises ``ValueError`` (bad values, files or fields) or ``OSError``
    (missing, unreadable or unwritable paths) with a message that names the culprit.
    Set ``FAULTBED_DEBUG=1`` to see the traceback instead.
    """
    from faultbed.detector.processes import terminate_on_signals

    try:
        # SIGTERM unwinds like Ctrl-C: workers stopped, temporary files removed.
        with terminate_on_signals():
            status = cli.main(args=argv, prog_name="faultbed", standalone_mode=False)
    except BaseException as exc:  # every way out is decided in one place
        _exit_on(exc)
    # Non-standalone click returns the exit code of `ctx.exit`; success just returns.
    if isinstance(status, int) and status != 0:
        sys.exit(status)


def _signal_in_chain(exc: BaseException) -> BaseException | None:
    """The :class:`Terminated`, ``KeyboardInterrupt`` or ``click.Abort`` that ``exc``
    is or was raised while handling, if any."""
    from faultbed.detector.processes import Terminated

    seen: set[int] = set()
    e: BaseException | None = exc
    while e is not None and id(e) not in seen:
        if isinstance(e, Terminated | KeyboardInterrupt | click.exceptions.Abort):
            return e
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return None


def _exit_on(exc: BaseException) -> None:
    """Exit with the status and the one line ``exc`` calls for; re-raise what is not
    an expected error (a bug keeps its traceback)."""
    from faultbed.detector.processes import Terminated

    # A library that catches everything (dm_control's MJCF parser does) may turn a
    # signal into its own error: the signal, found in the chain, still decides.
    stop = _signal_in_chain(exc)
    if isinstance(stop, Terminated):
        click.echo(f"faultbed: terminated ({signal.Signals(stop.signum).name})", err=True)
        sys.exit(128 + stop.signum)
    if stop is not None:
        click.echo("faultbed: aborted", err=True)
        sys.exit(130)
    if isinstance(exc, click.exceptions.Exit):
        sys.exit(exc.exit_code)
    if isinstance(exc, click.UsageError):
        # One line, like every other error; the verb's --help has the rest.
        command = exc.ctx.command_path if exc.ctx else "faultbed"
        click.echo(f"faultbed: error: {exc.format_message()} (see '{command} --help')", err=True)
        sys.exit(exc.exit_code)
    if isinstance(exc, click.ClickException):
        click.echo(f"faultbed: error: {exc.format_message()}", err=True)
        sys.exit(exc.exit_code)
    if isinstance(exc, MissingExtra):  # an optional extra is not installed: name it
        click.echo(f"faultbed: error: {exc}", err=True)
        sys.exit(2)
    if isinstance(exc, ValueError | OSError | KeyError) and not os.environ.get("FAULTBED_DEBUG"):
        message = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        click.echo(f"faultbed: error: {message}", err=True)
        sys.exit(2)
    raise exc


if __name__ == "__main__":  # pragma: no cover
    main()
