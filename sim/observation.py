"""Observation-only effects: transforms of the channel row after the simulator's step.

A stuck sensor changes what is recorded, not what the robot does: nothing inside the
physics step reads it. :class:`FreezeChannels` applies
:attr:`Effects.frozen_channels <sim.effects.Effects.frozen_channels>` to each row the
simulator returns.

The GNSS offset (``gnss_offset_enu``) stays inside the receiver model: it is added
when the receiver computes a solution and is held with that solution between its
updates (and with the last height of a 2-D fix), which a transform of every row could
not reproduce.
"""

from __future__ import annotations

from collections.abc import Set

import numpy as np
from faultbed.sim.channels import CHANNEL_INDEX


class FreezeChannels:
    """Hold the named channels at their value in the previous row.

    Call it on every row, in order, frozen or not: it remembers the last row it
    returned. A frozen channel keeps the value it had before the freeze began, however
    long it lasts; the first row of a run has nothing to hold and passes unchanged.

    Examples
    --------
    >>> freeze = FreezeChannels()
    >>> freeze(np.array([1.0, 2.0]), set()).tolist()
    [1.0, 2.0]
    >>> freeze(np.array([5.0, 6.0]), {"wheel.fl.current"}).tolist()
    [5.0, 2.0]
    >>> freeze(np.array([7.0, 8.0]), {"wheel.fl.current"}).tolist()
    [7.0, 2.0]
    """

    def __init__(self) -> None:
        self._last: np.ndarray | None = None
        self._index: dict[frozenset[str], list[int]] = {}

    def __call__(self, row: np.ndarray, channels: Set[str]) -> np.ndarray:
        """Overwrite ``row``'s frozen channels in place with the last row's; return it.

        Raises
        ------
        ValueError
            For a channel name that is not in :data:`~sim.channels.CHANNELS`.
        """
        last = self._last
        if last is None:
            self._last = row.copy()
            return row
        if channels:
            for j in self._indices(channels):
                row[j] = last[j]
        last[:] = row
        return row

    def _indices(self, names: Set[str]) -> list[int]:
        key = frozenset(names)
        idx = self._index.get(key)
        if idx is None:
            unknown = sorted(key - set(CHANNEL_INDEX))
            if unknown:
                raise ValueError(f"frozen_channels: unknown channel {unknown[0]!r}")
            idx = self._index[key] = [CHANNEL_INDEX[c] for c in key]
        return idx
