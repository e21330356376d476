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
