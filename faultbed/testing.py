"""A pytest plugin: fixtures and a helper to test an online method against faultbed.

Installed with faultbed (the ``pytest11`` entry point), so a project's own tests read::

    from faultbed.testing import evaluate_method

    def test_my_method_finds_the_faults(faultbed_tiny):
        result = evaluate_method(MyMethod, faultbed_tiny)
        assert result.vus_pr.low > 0.1
        assert result.vus_pr.mean > result.random.vus_pr.mean  # beats random questions

``faultbed_tiny`` is the ``tiny`` suite's dataset, built once into pytest's cache
folder (``.pytest_cache``) and reused while the suite is unchanged (its folder is
named by the suite's content). :func:`evaluate_method` runs the online protocol
(:func:`faultbed.detector.evaluation.online_eval.evaluate_online`) and returns the
method's figures, each a :class:`Figure` (mean and 95 % interval over test seeds).
Nothing heavy is imported until a fixture or the helper is used.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import pytest

__all__ = ["Figure", "MethodResult", "evaluate_method", "faultbed_tiny"]


class Figure(NamedTuple):
    """One figure over test seeds: its mean and 95 % interval (NaN when undefined)."""

    mean: float
    low: float
    high: float


def _figure(d: Any) -> Figure:
    def f(v: Any) -> float:
        return float("nan") if v is None else float(v)

    d = d or {}
    return Figure(f(d.get("mean")), f(d.get("lo")), f(d.get("hi")))


@dataclass(frozen=True)
class MethodResult:
    """A method's row of the online leaderboard, figure by figure."""

    name: str
    row: dict
    random: MethodResult | None = None

    def __getattr__(self, figure: str) -> Figure:
        if figure.startswith("_") or figure not in self.row:
            raise AttributeError(f"{self.name}: no figure {figure!r}")
        return _figure(self.row[figure])


def evaluate_method(
    method: type, dataset: str | Path, *, options: dict | None = None, **kwargs: Any
) -> MethodResult:
    """Run ``method`` (a class of the online protocol) on ``dataset``; its figures.

    ``kwargs`` go to :func:`~faultbed.detector.evaluation.online_eval.evaluate_online`
    (``operator``, ``delay_s``, ``flip_prob``, ``budget``, ``out``). ``result.random``
    is the same method asking at random at its own number of answers (None if it
    never asks).
    """
    from faultbed.detector.evaluation.online_eval import evaluate_online

    board = evaluate_online(dataset, [(method, options or {})], **kwargs)
    rows = [r for r in board.rows if not r.get("constant")]
    own = next(r for r in rows if not r["name"].endswith(", random at equal answers"))
    rnd = next((r for r in rows if r["name"].endswith(", random at equal answers")), None)
    random = MethodResult(rnd["name"], rnd) if rnd is not None else None
    return MethodResult(own["name"], own, random)


@pytest.fixture(scope="session")
def faultbed_tiny(pytestconfig: pytest.Config, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The ``tiny`` suite's dataset, built once into pytest's cache and reused (into a
    temporary folder when the cache is disabled, ``-p no:cacheprovider``)."""
    from faultbed.detector.pipeline.dataset import build_dataset, load_suite

    suite = load_suite("tiny")
    cache = getattr(pytestconfig, "cache", None)
    root = Path(cache.mkdir("faultbed-datasets")) if cache else tmp_path_factory.mktemp("fb")
    folder = root / f"{suite.name}-{suite.fingerprint()[:12]}"
    build_dataset(suite, folder)
    return folder
