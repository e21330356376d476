"""``python -m faultbed.detector.compile`` (run by ``make install``) reaches every kernel."""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = {"models": "faultbed.models", "detector": "faultbed.detector"}


def kernels() -> list[tuple[str, str]]:
    """(module, function) of every ``@njit`` kernel called from Python: not inlined,
    and not called from another kernel (those compile into their callers)."""
    found, called = [], set()
    for folder, package in PACKAGES.items():
        for path in sorted((ROOT / folder).rglob("*.py")):
            tree = ast.parse(path.read_text())
            for node in tree.body:
                if not isinstance(node, ast.FunctionDef):
                    continue
                jit = [ast.unparse(d) for d in node.decorator_list if "njit" in ast.unparse(d)]
                if not jit:
                    continue
                called |= {
                    c.func.id
                    for c in ast.walk(node)
                    if isinstance(c, ast.Call) and isinstance(c.func, ast.Name)
                }
                if "inline" not in jit[0]:
                    rel = path.relative_to(ROOT / folder).with_suffix("")
                    found.append((".".join([package, *rel.parts]), node.name))
    return [(m, f) for m, f in found if f not in called]


def test_every_kernel_is_compiled_by_the_warm_up() -> None:
    from faultbed.detector.compile import compile_kernels

    found = kernels()
    assert len(found) >= 8  # the scan found the kernels
    compile_kernels()
    missing = [
        f"{m}.{f}" for m, f in found if not getattr(importlib.import_module(m), f).signatures
    ]
    assert not missing, missing
