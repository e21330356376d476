"""Every module, name and source file the docs mention exists.

The docs name code the way a reader would look it up: ``faultbed.models.rls`` (a
dotted name) or ``detector/online/journal.py`` (a file in the tree). A move that
leaves a page pointing at nothing fails here.
"""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = sorted([*ROOT.glob("docs/*.md"), ROOT / "README.md", *ROOT.glob("CONTRIBUTING.md")])
# faultbed.json, faultbed.faults (an entry-point group) and a bag's faultbed.* metadata
# keys are not code: only the subpackages, leaf modules and public names are.
DOTTED = re.compile(
    r"`(faultbed\.(?:sim|scenarios|models|detector|clock|files|checks|[A-Z]\w*|"
    r"load_scenario|make_teacher|load_teacher|register_teacher|vus_pr|simulate)"
    r"(?:\.[A-Za-z_]\w*)*)"
)
FILE = re.compile(
    r"`((?:sim|scenarios|models|detector|faultbed|tests|studies)/[\w/.-]*\.(?:py|toml|xml))`"
)


def _resolve(dotted: str) -> object:
    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ModuleNotFoundError:
            continue
        for attr in parts[cut:]:
            obj = getattr(obj, attr)
        return obj
    raise ModuleNotFoundError(dotted)


# files a guide tells the reader to create
CREATED = {"scenarios/faults/cargo_shift.py"}


def _mentions(pattern: re.Pattern[str]) -> list[tuple[str, str]]:
    found = {(p.name, m) for p in PAGES for m in pattern.findall(p.read_text())}
    return sorted((page, m) for page, m in found if m not in CREATED)


def test_the_pages_mention_code_at_all() -> None:
    assert len(_mentions(DOTTED)) > 20 and len(_mentions(FILE)) > 20


@pytest.mark.parametrize(("page", "dotted"), _mentions(DOTTED))
def test_dotted_names_resolve(page: str, dotted: str) -> None:
    try:
        _resolve(dotted.rstrip("."))
    except (ImportError, AttributeError) as exc:
        pytest.fail(f"{page}: `{dotted}` does not resolve ({exc})")


@pytest.mark.parametrize(("page", "path"), _mentions(FILE))
def test_source_files_exist(page: str, path: str) -> None:
    assert (ROOT / path).exists(), f"{page}: `{path}` is not in the tree"
