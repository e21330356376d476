"""MiniRocket features (moved into a package; split follows)."""

from faultbed.models.minirocket.kernels import (
    MiniRocketParams,
    MiniRocketStream,
    fit_minirocket,
    stack_windows,
    transform_at_ends,
    transform_series,
    transform_windows,
)

__all__ = [
    "MiniRocketParams",
    "MiniRocketStream",
    "fit_minirocket",
    "stack_windows",
    "transform_at_ends",
    "transform_series",
    "transform_windows",
]
