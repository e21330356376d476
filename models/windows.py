"""Sliding windows over (T, C) series, with online semantics.

A window *ending at step t* holds samples ``t - L + 1 .. t`` (only the past and the
present), so its label is the target at t, as the online detector sees it.

Examples
--------
>>> import numpy as np
>>> window_ends(10, 4, 3).tolist()
[3, 6, 9]
>>> stack_windows(np.arange(12.0).reshape(6, 2), np.array([2, 5]), 3)[1].tolist()
[[6.0, 8.0, 10.0], [7.0, 9.0, 11.0]]
"""

from __future__ import annotations

import numpy as np

__all__ = ["stack_windows", "window_ends"]


def window_ends(n_steps: int, window: int, stride: int = 1) -> np.ndarray:
    """Ends of the length-``window`` windows of a series at ``stride``.

    The ends are ``window - 1 + j * stride`` up to ``n_steps - 1``; empty when the
    series is shorter than the window.
    """
    if int(window) != window or window < 1:
        raise ValueError(f"window must be an integer >= 1, got {window}")
    if int(stride) != stride or stride < 1:
        raise ValueError(f"stride must be an integer >= 1, got {stride}")
    return np.arange(int(window) - 1, int(n_steps), int(stride), dtype=np.int64)


def stack_windows(x: np.ndarray, ends: np.ndarray, window: int) -> np.ndarray:
    """Copy the windows ending at ``ends`` into aeon's (n, C, L) layout, float32."""
    a = np.asarray(x)
    if a.ndim != 2:
        raise ValueError(f"expected a (T, C) series, got shape {a.shape}")
    e = np.asarray(ends, dtype=np.int64).reshape(-1)
    if e.size and (e.min() < window - 1 or e.max() >= a.shape[0]):
        raise ValueError(f"window ends must lie in [{window - 1}, {a.shape[0]})")
    idx = e[:, None] + np.arange(-int(window) + 1, 1)[None, :]
    return np.ascontiguousarray(np.transpose(a[idx], (0, 2, 1)), dtype=np.float32)
