"""river's online learners as online methods (``faultbed eval --online``).

river (``pip install 'faultbed[river]'``) is the online-learning library Python users
know; its ``learn_one`` / ``score_one`` convention is the one faultbed's online
protocol follows (:mod:`faultbed.detector.evaluation.online_eval`). Two rows:

- :class:`HalfSpaceTrees`: river's streaming anomaly detector, unsupervised: it
  learns from every sample and never asks;
- :class:`LogisticOnAnswers`: a river logistic regression on the standardised raw
  channels that learns only from the operator's answers, asking when its probability
  of a fault is uncertain (between ``low`` and ``high``), so the questions drive it.

A sample is handed to river as a dict of the finite channels (river's models take
missing keys, not NaN).

Examples
--------
>>> m = HalfSpaceTrees()
>>> m.reset(["a", "b"], ["V", "A"], 50.0)
>>> import numpy as np
>>> s = [m.score_one(np.array([0.1 * i, 1.0])) for i in range(5)]
>>> len(s), m.wants_label()
(5, False)
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["HalfSpaceTrees", "LogisticOnAnswers"]


def _river() -> Any:
    from faultbed.models.extras import require

    require("river", extra="river", what="the river online methods")
    import river.anomaly
    import river.linear_model
    import river.optim
    import river.preprocessing

    return river


def _as_dict(names: Sequence[str], x: np.ndarray) -> dict[str, float]:
    return {n: float(v) for n, v in zip(names, x, strict=True) if np.isfinite(v)}


class HalfSpaceTrees:
    """river's ``HalfSpaceTrees`` behind a min-max scaler; unsupervised, never asks."""

    name = "river HalfSpaceTrees"
    warmup = 1

    def __init__(self, n_trees: int = 10, height: int = 8, window_size: int = 250, seed: int = 0):
        river = _river()
        self.model = river.preprocessing.MinMaxScaler() | river.anomaly.HalfSpaceTrees(
            n_trees=n_trees, height=height, window_size=window_size, seed=seed
        )
        self.names: list[str] = []

    def reset(self, channels: Sequence[str], units: Sequence[str], rate_hz: float) -> None:
        """A mission starts: the trees carry over."""
        self.names = list(channels)

    def score_one(self, x: np.ndarray) -> float:
        """Score, then learn, the sample."""
        d = _as_dict(self.names, x)
        s = float(self.model.score_one(d))
        self.model.learn_one(d)
        return s

    def wants_label(self) -> bool:
        """Never: it learns without labels."""
        return False

    def learn_one(self, step: int, y: int) -> None:
        """Not called (it never asks); an answer would be ignored."""


class LogisticOnAnswers:
    """river's logistic regression on standardised channels, taught by the answers.

    It scores each sample with its probability of a fault, asks when that is between
    ``low`` and ``high`` (uncertainty sampling), and learns the answered sample with its
    label. Samples wait for their answer for ``keep`` steps.
    """

    name = "river logistic regression on answers"
    warmup = 1

    def __init__(self, low: float = 0.2, high: float = 0.8, keep: int = 1000, lr: float = 0.05):
        river = _river()
        self.scaler = river.preprocessing.StandardScaler()
        self.model = river.linear_model.LogisticRegression(optimizer=river.optim.SGD(lr))
        self.low, self.high, self.keep = float(low), float(high), int(keep)
        self.names: list[str] = []
        self.seen: OrderedDict[int, dict[str, float]] = OrderedDict()
        self.k = -1
        self.p = 0.5

    def reset(self, channels: Sequence[str], units: Sequence[str], rate_hz: float) -> None:
        """A mission starts: the model and the scaler carry over."""
        self.names = list(channels)

    def score_one(self, x: np.ndarray) -> float:
        """The probability of a fault at this sample."""
        self.k += 1
        d = _as_dict(self.names, x)
        self.scaler.learn_one(d)
        z = self.scaler.transform_one(d)
        self.seen[self.k] = z
        while len(self.seen) > self.keep:
            self.seen.popitem(last=False)
        self.p = float(self.model.predict_proba_one(z).get(True, 0.0))
        return self.p

    def wants_label(self) -> bool:
        """Ask when the probability is uncertain."""
        return self.low <= self.p <= self.high

    def learn_one(self, step: int, y: int) -> None:
        """Learn the sample of ``step`` with the operator's label (if still kept)."""
        z = self.seen.get(int(step))
        if z is not None:
            self.model.learn_one(z, bool(y))
