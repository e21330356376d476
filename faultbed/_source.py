"""Run from a source checkout without installing it (``PYTHONPATH=path/to/checkout``).

In the source tree the subpackages of :mod:`faultbed` are the folders beside this one
(``sim/``, ``scenarios/``, ``models/``, ``detector/``); an install maps them under
``faultbed/`` (``pyproject.toml``, ``[tool.setuptools.package-dir]``). An editable
install records that mapping for *its* checkout only, so a second checkout (a git
worktree) put first on ``PYTHONPATH`` would import its own ``faultbed`` but the first
checkout's subpackages. This finder resolves the four names to the folders beside
this package whenever they are there, which is a no-op for an installed wheel.
"""

from __future__ import annotations

import importlib.abc
import importlib.util
import sys
from pathlib import Path

SUBPACKAGES = ("sim", "scenarios", "models", "detector")


class _SourceTreeFinder(importlib.abc.MetaPathFinder):
    def __init__(self, root: Path) -> None:
        self.root = root

    def find_spec(self, fullname, path=None, target=None):
        parent, _, child = fullname.rpartition(".")
        if parent != "faultbed" or child not in SUBPACKAGES:
            return None
        init = self.root / child / "__init__.py"
        return importlib.util.spec_from_file_location(
            fullname, init, submodule_search_locations=[str(init.parent)]
        )


def install() -> None:
    """Put the finder first on ``sys.meta_path`` when this package sits in a source tree."""
    here = Path(__file__).resolve().parent
    root = here.parent
    if (here / "sim").is_dir() or not all(
        (root / s / "__init__.py").is_file() for s in SUBPACKAGES
    ):
        return  # an installed wheel: the subpackages are inside this folder
    if not any(isinstance(f, _SourceTreeFinder) for f in sys.meta_path):
        sys.meta_path.insert(0, _SourceTreeFinder(root))
