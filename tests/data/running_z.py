"""The online method of docs/benchmark-your-online-method.md, importable for .ci/run's gate
(tests/detector/evaluation/test_online_eval.py keeps the two the same)."""

import numpy as np


class RunningZ:
    """max |z| against a running mean and variance; asks above 3, learns an offset."""

    name = "running z"
    warmup = 50

    def __init__(self):
        self.mean = self.var = None
        self.n, self.offset, self.z = 0, 0.0, 0.0

    def reset(self, channels, units, rate_hz):
        self.t = 0

    def score_one(self, x):
        x = np.nan_to_num(x)
        if self.mean is None:
            self.mean, self.var = x.copy(), np.ones_like(x)
        self.z = float(np.max(np.abs(x - self.mean) / np.sqrt(self.var + 1e-9)))
        self.n, self.t = self.n + 1, self.t + 1
        a = 1.0 / min(self.n, 500)
        self.mean += a * (x - self.mean)
        self.var += a * ((x - self.mean) ** 2 - self.var)
        return self.z + self.offset if self.t >= self.warmup else float("nan")

    def wants_label(self):
        return self.z > 3.0

    def learn_one(self, step, y):
        self.offset += 0.5 if y else -0.1
