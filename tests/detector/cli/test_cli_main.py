"""The command line's entry point: verbs are listed, errors are one line and exit 2."""

from __future__ import annotations

import importlib
import subprocess
import sys

import click
import pytest
from faultbed.detector.cli import VERBS, main


def run_main(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    try:
        main(args)
        code = 0
    except SystemExit as exc:
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


def leaf_commands(verb: str) -> list[list[str]]:
    """The argument paths of every leaf command under a verb (groups expanded)."""
    command = importlib.import_module(VERBS[verb][0]).command
    if isinstance(command, click.Group):
        return [[verb, name] for name in command.list_commands(None)]  # type: ignore[arg-type]
    return [[verb]]


@pytest.mark.parametrize("verb", list(VERBS))
def test_every_verb_has_help_and_quiet(verb: str, capsys: pytest.CaptureFixture[str]) -> None:
    for path in leaf_commands(verb):
        code, out, _ = run_main([*path, "--help"], capsys)
        assert code == 0
        assert f"faultbed {' '.join(path)}" in out
        assert "--quiet" in out, path


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["nosuchverb"], "No such command"),
        (["generate", "--scenario", "nominal", "--out", "x"], "--seed"),
        (["inspect"], "Missing argument"),
    ],
)
def test_usage_errors_are_one_line(
    args: list[str], needle: str, capsys: pytest.CaptureFixture[str]
) -> None:
    code, _, err = run_main(args, capsys)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("faultbed: error:") and needle in lines[0]


def test_library_errors_are_one_line(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "nope.parquet"
    code, _, err = run_main(["inspect", str(missing)], capsys)
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and "nope.parquet" in err


def test_top_level_help_imports_no_heavy_module() -> None:
    code = (
        "import sys; from faultbed.detector.cli import main\n"
        "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
        "heavy = [m for m in ('torch', 'mujoco', 'numba', 'tsfm_public') if m in sys.modules]\n"
        "print('HEAVY=' + ','.join(heavy))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "HEAVY="
    assert "generate" in out.stdout


@pytest.mark.parametrize("given, expected", [(None, 1), ("2", 2)])
def test_the_online_verb_loads_openblas_for_one_thread_unless_told(given, expected):
    """`faultbed online` runs BLAS on one thread; OpenBLAS is loaded for one thread
    (its buffers for more would count in the run's memory) unless the user set it."""
    import os

    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    if given is not None:
        env["OPENBLAS_NUM_THREADS"] = given
    code = (
        "import faultbed.detector.cli.online\n"
        "from threadpoolctl import threadpool_info\n"
        "print(max(i['num_threads'] for i in threadpool_info() if i['internal_api'] == 'openblas'))"
    )
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-1000:]
    assert int(out.stdout.split()[-1]) == min(expected, os.cpu_count() or 1)
