"""Fault kinds from outside the package: FAULTBED_FAULT_MODULES (names or file paths)
and the ``faultbed.faults`` entry-point group of installed packages."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

FAULTBED = Path(sys.executable).parent / "faultbed"

KIND = '''
from dataclasses import dataclass

from faultbed.scenarios.faults import Fault, param, register_fault


@register_fault
@dataclass(frozen=True, kw_only=True)
class {cls}(Fault):
    """A test kind that does nothing measurable."""

    kind = "{kind}"

    gain: float = param(unit="1", doc="a gain", default=1.0, low=0)

    def apply(self, effects, level):
        pass
'''


def run(args: list[str], cwd: Path, **env: str) -> subprocess.CompletedProcess[str]:
    full = {k: v for k, v in os.environ.items() if k != "FAULTBED_FAULT_MODULES"}
    full.update(env)
    return subprocess.run(
        [str(FAULTBED), *args], cwd=cwd, env=full, capture_output=True, text=True, timeout=120
    )


def test_file_path_and_module_name(tmp_path: Path) -> None:
    (tmp_path / "wobble.py").write_text(KIND.format(cls="Wobble", kind="wobble"))
    done = run(["scenarios", "kinds", "-q"], tmp_path, FAULTBED_FAULT_MODULES="./wobble.py")
    assert done.returncode == 0, done.stderr
    assert "wobble" in done.stdout.split()
    # An absolute path works too, from anywhere.
    done = run(
        ["scenarios", "kinds", "-q"], Path("/"), FAULTBED_FAULT_MODULES=str(tmp_path / "wobble.py")
    )
    assert done.returncode == 0 and "wobble" in done.stdout.split(), done.stderr
    # A bare name is a module on the Python path; the current folder is not on it.
    done = run(["scenarios", "kinds", "-q"], tmp_path, FAULTBED_FAULT_MODULES="wobble")
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in done.stderr
    assert "'wobble'" in lines[0] and "./wobble.py" in lines[0]
    # ... and works once it is.
    path = os.pathsep.join([str(tmp_path), os.environ.get("PYTHONPATH", "")])
    done = run(
        ["scenarios", "kinds", "-q"], tmp_path, FAULTBED_FAULT_MODULES="wobble", PYTHONPATH=path
    )
    assert done.returncode == 0 and "wobble" in done.stdout.split(), done.stderr


@pytest.mark.parametrize(
    ("text", "entry", "needle"),
    [
        (None, "./missing.py", "no such Python file"),
        ("raise RuntimeError('boom')\n", "./broken.py", "RuntimeError: boom"),
        ("def f(:\n", "./broken.py", "SyntaxError"),
        (None, "no_such_module_xyz", "cannot import fault module"),
        (KIND.format(cls="Again", kind="overload"), "./broken.py", "already registered"),
    ],
)
def test_bad_fault_module_is_one_line(
    tmp_path: Path, text: str | None, entry: str, needle: str
) -> None:
    if text is not None:
        (tmp_path / "broken.py").write_text(text)
    done = run(["scenarios", "kinds", "-q"], tmp_path, FAULTBED_FAULT_MODULES=entry)
    assert done.returncode == 2, done.stdout
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert lines[0].startswith("faultbed: error: FAULTBED_FAULT_MODULES") and needle in lines[0]


def _fake_distribution(root: Path, value: str) -> None:
    """An installed-looking package: a module plus a dist-info declaring the entry point."""
    pkg = root / "shaker_pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "faults.py").write_text(KIND.format(cls="Shaker", kind="shaker"))
    info = root / "shaker_pkg-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: shaker-pkg\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text(f"[faultbed.faults]\nshaker = {value}\n")


def test_entry_points_of_installed_packages(tmp_path: Path) -> None:
    site = tmp_path / "site"
    site.mkdir()
    _fake_distribution(site, "shaker_pkg.faults")
    path = os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")])
    done = run(["scenarios", "kinds", "-q"], tmp_path, PYTHONPATH=path)
    assert done.returncode == 0, done.stderr
    assert "shaker" in done.stdout.split()
    # And a scenario may use the kind.
    (tmp_path / "s.toml").write_text(
        '[mission]\nduration_s = 10\n[[faults]]\nkind = "shaker"\nstart = 1\nduration = 2\n'
    )
    done = run(["scenarios", "validate", "s.toml"], tmp_path, PYTHONPATH=path)
    assert done.returncode == 0 and "1 fault" in done.stderr, done.stderr


def test_broken_entry_point_is_one_line(tmp_path: Path) -> None:
    site = tmp_path / "site"
    site.mkdir()
    _fake_distribution(site, "shaker_pkg.nothing_here")
    path = os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")])
    done = run(["scenarios", "kinds", "-q"], tmp_path, PYTHONPATH=path)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "faultbed.faults:shaker" in lines[0] and "shaker-pkg" in lines[0]
