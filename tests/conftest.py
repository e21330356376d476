"""Test-session order: the longest test starts first.

``make test`` spreads the suite over both cores (pytest-xdist). The end-to-end run of
the `quick` preset takes about a third of the suite's time on its own; started last,
it would run alone at the end while the other core idles. Moving it to the front
lets the other worker take everything else meanwhile. Order changes nothing else:
every test sets up what it needs.
"""

from __future__ import annotations

import pytest

#: Test files that take the longest, started first, in this order.
FIRST = ("tests/e2e/", "tests/models/test_teacher_tspulse.py", "tests/detector/pipeline/")


def _rank(item: pytest.Item) -> int:
    for i, prefix in enumerate(FIRST):
        if item.nodeid.startswith(prefix):
            return i
    return len(FIRST)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    items.sort(key=_rank)  # stable: within a rank, the files' own order
