"""The import rules of docs/architecture.md, read from the source with ``ast``.

scenarios -> sim; detector -> scenarios, models; models imports none of sim, scenarios,
detector; sim imports none of the other three; the leaf modules (faultbed.clock,
.files, .checks) import nothing of faultbed's. Lazy imports inside functions count too:
a rule broken at call time is still broken.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LEAVES = ("faultbed.clock", "faultbed.files", "faultbed.checks", "faultbed.kernels")
FORBIDDEN = {
    "sim": ("faultbed.scenarios", "faultbed.models", "faultbed.detector"),
    "scenarios": ("faultbed.models", "faultbed.detector"),
    "models": ("faultbed.sim", "faultbed.scenarios", "faultbed.detector"),
}


def imported(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def _sources(folder: str) -> list[Path]:
    return sorted((ROOT / folder).rglob("*.py"))


@pytest.mark.parametrize("folder", sorted(FORBIDDEN))
def test_lower_layers_do_not_import_higher_ones(folder: str) -> None:
    broken = []
    for path in _sources(folder):
        for name in imported(path):
            if name.startswith(FORBIDDEN[folder]):
                broken.append(f"{path.relative_to(ROOT)} imports {name}")
    assert not broken, "\n".join(broken)


def test_no_module_imports_a_folder_by_its_bare_name() -> None:
    bare = ("sim", "scenarios", "models", "detector")
    broken = [
        f"{p.relative_to(ROOT)} imports {n}"
        for folder in (*bare, "faultbed", "tests")
        for p in _sources(folder)
        for n in imported(p)
        if n.split(".")[0] in bare
    ]
    assert not broken, "\n".join(broken)


def test_the_library_never_imports_the_command_line() -> None:
    # verbs parse, call the library and print; the library knows no verb
    broken = [
        f"{p.relative_to(ROOT)} imports {n}"
        for p in _sources("detector")
        if "cli" not in p.relative_to(ROOT).parts
        for n in imported(p)
        if n.startswith("faultbed.detector.cli")
    ]
    assert not broken, "\n".join(broken)


@pytest.mark.parametrize("leaf", LEAVES)
def test_leaf_modules_import_nothing_of_faultbed(leaf: str) -> None:
    path = ROOT / "faultbed" / (leaf.split(".")[1] + ".py")
    assert not [n for n in imported(path) if n.startswith("faultbed")]


def test_the_rule_reader_sees_lazy_imports(tmp_path: Path) -> None:
    src = tmp_path / "m.py"
    src.write_text("def f():\n    from faultbed.detector.online import X\n")
    assert "faultbed.detector.online" in imported(src)
