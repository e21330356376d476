"""Pre-drawn noise: standard normals drawn in fixed chunks, one row per 50 Hz sample.

Drawing a whole chunk at once keeps the hot loop free of generator calls, and because
every sample consumes exactly one row whatever happens in the simulation (faults
included), a run's random numbers never depend on its effects.
"""

from __future__ import annotations

import numpy as np

CHUNK = 1024


class NormalRows:
    """Rows of ``width`` standard normals, one per call of :meth:`next`, as Python lists.

    Examples
    --------
    >>> import numpy as np
    >>> a = NormalRows(np.random.default_rng(1), 3)
    >>> b = NormalRows(np.random.default_rng(1), 3)
    >>> [a.next() for _ in range(2000)][-1] == [b.next() for _ in range(2000)][-1]
    True
    """

    def __init__(self, rng: np.random.Generator, width: int, chunk: int = CHUNK):
        self._rng = rng
        self._width = width
        self._chunk = chunk
        self._rows: list[list[float]] = []
        self._i = 0

    def next(self) -> list[float]:
        """The next row of normals (a list of ``width`` floats)."""
        if self._i >= len(self._rows):
            self._rows = self._rng.standard_normal((self._chunk, self._width)).tolist()
            self._i = 0
        row = self._rows[self._i]
        self._i += 1
        return row
