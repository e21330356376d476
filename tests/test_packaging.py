"""The distribution installs one import package, ``faultbed``, with its data files."""

from __future__ import annotations

import importlib
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import faultbed

ROOT = Path(__file__).resolve().parents[1]
SOURCE_FOLDERS = ("sim", "scenarios", "models", "detector")


def _pyproject() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())


def test_every_source_folder_is_a_listed_subpackage() -> None:
    listed = set(_pyproject()["tool"]["setuptools"]["packages"])
    found = {"faultbed"}
    for top in SOURCE_FOLDERS:
        for init in (ROOT / top).rglob("__init__.py"):
            parts = init.parent.relative_to(ROOT).parts
            found.add(".".join(("faultbed", *parts)))
    assert listed == found, (
        f"pyproject lists {sorted(listed - found)}, misses {sorted(found - listed)}"
    )


def test_the_wheel_holds_only_faultbed(tmp_path: Path) -> None:
    # built from a copy: setuptools writes build/ and egg-info beside the sources
    import shutil

    src = tmp_path / "src"
    ignore = shutil.ignore_patterns("__pycache__", "*.egg-info", "build")
    for folder in ("faultbed", *SOURCE_FOLDERS):
        shutil.copytree(ROOT / folder, src / folder, ignore=ignore)
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, src / name)
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--no-build-isolation",
         "-w", str(tmp_path), str(src)],
        check=True, capture_output=True,
    )  # fmt: skip
    (wheel,) = tmp_path.glob("faultbed-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert {n.split("/")[0] for n in names} == {
        "faultbed",
        wheel.name.split("-py")[0] + ".dist-info",
    }
    for data in (
        "faultbed/sim/robot.xml",
        "faultbed/detector/pipeline/presets/default.toml",
        "faultbed/detector/pipeline/suites/scenarios/benchmark.toml",
        "faultbed/scenarios/library/power_drain.toml",
        "faultbed/models/teacher/pretrained/tspulse-faultbed/model.safetensors",
    ):
        assert data in names, data


def test_every_public_name_resolves_to_its_module() -> None:
    for name, module in faultbed._API.items():
        value = getattr(faultbed, name)
        assert value is getattr(importlib.import_module(module), name)
    assert set(faultbed.__all__) == {"__version__", *faultbed._API}


def test_unknown_public_name_is_an_attribute_error() -> None:
    try:
        faultbed.no_such_thing  # noqa: B018
    except AttributeError as exc:
        assert "no_such_thing" in str(exc)
    else:
        raise AssertionError("faultbed.no_such_thing resolved")


def test_import_is_cheap_and_the_runtime_never_needs_torch() -> None:
    code = (
        "import sys, faultbed, faultbed.detector.online.detector\n"
        "names = ('torch', 'mujoco', 'dm_control', 'tsfm_public')\n"
        "heavy = [m for m in names if m in sys.modules]\n"
        "print(','.join(heavy))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)
    assert out.stdout.strip() == ""


def test_python_dash_m_faultbed_is_the_command_line() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "faultbed", "--help"], capture_output=True, text=True, check=True
    )
    assert "generate" in out.stdout and "online" in out.stdout


def test_a_second_checkout_imports_its_own_subpackages(tmp_path: Path) -> None:
    # an editable install maps faultbed.sim to *its* checkout; a worktree put first on
    # PYTHONPATH must still get its own folders (faultbed/_source.py)
    import shutil

    for folder in ("faultbed", "sim"):
        shutil.copytree(
            ROOT / folder, tmp_path / folder, ignore=shutil.ignore_patterns("__pycache__")
        )
    for folder in ("scenarios", "models", "detector"):
        (tmp_path / folder).mkdir()
        (tmp_path / folder / "__init__.py").write_text("")
    code = "import faultbed.sim.channels as c; print(c.__file__)"
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        check=True,
        cwd=tmp_path,
        env={"PYTHONPATH": str(tmp_path), "PATH": "/usr/bin"},
    )
    assert Path(out.stdout.strip()).resolve() == (tmp_path / "sim" / "channels.py").resolve()
