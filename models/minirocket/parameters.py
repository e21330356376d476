"""Fitted MiniRocket parameters: the aeon fit, validation and serialisation."""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from faultbed.models.minirocket.stream import LevelLayout, MiniRocketStream
from faultbed.models.minirocket.transform import make_lanes, make_plan

__all__ = ["MiniRocketParams", "fit_minirocket"]


@dataclass(frozen=True, eq=False)
class MiniRocketParams:
    """Fitted MiniRocket parameters, in aeon's layout.

    Attributes
    ----------
    window : int
        Window length L.
    n_channels : int
        Channels C of the input.
    n_channels_per_combination : (84 * n_dilations,) int32
    channel_indices : (sum of the above,) int32
    dilations : (n_dilations,) int32
    n_features_per_dilation : (n_dilations,) int32
    biases : (n_features,) float32
    """

    window: int
    n_channels: int
    n_channels_per_combination: np.ndarray
    channel_indices: np.ndarray
    dilations: np.ndarray
    n_features_per_dilation: np.ndarray
    biases: np.ndarray

    def __post_init__(self) -> None:
        _validate(self)
        object.__setattr__(self, "_plan", make_plan(self))
        object.__setattr__(self, "_lanes", make_lanes(self, self._plan))

    @property
    def n_features(self) -> int:
        """Number of features per window (84 x features per kernel)."""
        return int(self.biases.shape[0])

    @property
    def n_dilations(self) -> int:
        """Number of dilations."""
        return int(self.dilations.shape[0])

    def aeon_parameters(self) -> tuple[np.ndarray, ...]:
        """The tuple aeon's ``MiniRocket.parameters`` holds (for direct comparison)."""
        return (
            self.n_channels_per_combination,
            self.channel_indices,
            self.dilations,
            self.n_features_per_dilation,
            self.biases,
        )

    def to_arrays(self, prefix: str = "minirocket.") -> dict[str, np.ndarray]:
        """Arrays to store in an artifact (keys prefixed)."""
        return {
            prefix + "window": np.array(self.window, dtype=np.int64),
            prefix + "n_channels": np.array(self.n_channels, dtype=np.int64),
            prefix + "n_channels_per_combination": self.n_channels_per_combination,
            prefix + "channel_indices": self.channel_indices,
            prefix + "dilations": self.dilations,
            prefix + "n_features_per_dilation": self.n_features_per_dilation,
            prefix + "biases": self.biases,
        }

    @classmethod
    def from_arrays(
        cls, arrays: dict[str, np.ndarray], prefix: str = "minirocket."
    ) -> MiniRocketParams:
        """Restore from :meth:`to_arrays` output; raises ValueError on bad content."""
        expect = {
            "window": np.int64,
            "n_channels": np.int64,
            "n_channels_per_combination": np.int32,
            "channel_indices": np.int32,
            "dilations": np.int32,
            "n_features_per_dilation": np.int32,
            "biases": np.float32,
        }
        got = {}
        for name, dtype in expect.items():
            key = prefix + name
            if key not in arrays:
                raise ValueError(f"missing array {key!r}")
            a = np.asarray(arrays[key])
            if a.dtype != dtype:
                raise ValueError(f"array {key!r} has dtype {a.dtype}, expected {np.dtype(dtype)}")
            got[name] = a
        for name in ("window", "n_channels"):
            if got[name].shape != ():
                raise ValueError(f"array {prefix + name!r} must be a scalar")
        return cls(
            window=int(got["window"]),
            n_channels=int(got["n_channels"]),
            n_channels_per_combination=got["n_channels_per_combination"],
            channel_indices=got["channel_indices"],
            dilations=got["dilations"],
            n_features_per_dilation=got["n_features_per_dilation"],
            biases=got["biases"],
        )

    def stream(self) -> MiniRocketStream:
        """A new streaming transform for these parameters (scaled, finite samples)."""
        return MiniRocketStream(self)

    def stream_with(
        self,
        mean: np.ndarray,
        scale: np.ndarray,
        constant: bool = False,
        layout: LevelLayout | None = None,
    ) -> MiniRocketStream:
        """A streaming transform that scales raw samples and holds missing values.

        With ``layout`` the output is that layout's whole vector (level block and
        constant included, :mod:`faultbed.models.features`).
        """
        return MiniRocketStream(self, mean, scale, constant, layout)


def _validate(p: MiniRocketParams) -> None:
    def bad(msg: str) -> ValueError:
        return ValueError(f"MiniRocket parameters: {msg}")

    if p.n_channels < 1:
        raise bad(f"n_channels must be >= 1, got {p.n_channels}")
    for name, dtype in (
        ("n_channels_per_combination", np.int32),
        ("channel_indices", np.int32),
        ("dilations", np.int32),
        ("n_features_per_dilation", np.int32),
        ("biases", np.float32),
    ):
        a = getattr(p, name)
        if not isinstance(a, np.ndarray) or a.ndim != 1 or a.dtype != dtype:
            raise bad(f"{name} must be a 1-D {np.dtype(dtype)} array")
    n_dil = p.dilations.shape[0]
    if n_dil < 1 or p.n_features_per_dilation.shape[0] != n_dil:
        raise bad("dilations and n_features_per_dilation must have the same, non-zero length")
    if np.any(p.dilations < 1) or np.any(8 * p.dilations > p.window - 1):
        raise bad(f"dilations must lie in [1, (window - 1) / 8] for window {p.window}")
    if np.any(p.n_features_per_dilation < 1):
        raise bad("n_features_per_dilation must be >= 1")
    if p.n_channels_per_combination.shape[0] != 84 * n_dil:
        raise bad("n_channels_per_combination must have 84 entries per dilation")
    if np.any(p.n_channels_per_combination < 1):
        raise bad("n_channels_per_combination must be >= 1")
    if p.channel_indices.shape[0] != int(p.n_channels_per_combination.sum()):
        raise bad("channel_indices length does not match n_channels_per_combination")
    if np.any(p.channel_indices < 0) or np.any(p.channel_indices >= p.n_channels):
        raise bad(f"channel_indices must lie in [0, {p.n_channels})")
    if p.biases.shape[0] != 84 * int(p.n_features_per_dilation.sum()):
        raise bad("biases length does not match n_features_per_dilation")
    if not np.all(np.isfinite(p.biases)):
        raise bad("biases must be finite")


def fit_minirocket(
    windows: np.ndarray, n_kernels: int = 2000, *, seed: int, max_dilations_per_kernel: int = 32
) -> MiniRocketParams:
    """Fit aeon's MiniRocket on training windows and return its parameters.

    Parameters
    ----------
    windows : (n, C, L) array
        Training windows (aeon's layout), finite.
    n_kernels : int
        aeon's ``n_kernels``; rounded down to a multiple of 84 (2,000 gives 1,932).
    seed : int
        aeon's ``random_state``.
    max_dilations_per_kernel : int
        aeon's parameter of the same name.

    Notes
    -----
    aeon seeds numpy's global generator with ``seed``; the global state is saved and
    restored around the fit so that callers' global state is untouched.
    """
    from aeon.transformations.collection.convolution_based import MiniRocket

    x = np.asarray(windows)
    if x.ndim != 3 or x.shape[0] < 1:
        raise ValueError(f"expected windows of shape (n, C, L), got {x.shape}")
    if x.shape[2] < 9:
        raise ValueError(f"window length must be >= 9, got {x.shape[2]}")
    if not np.all(np.isfinite(x)):
        raise ValueError("training windows contain non-finite values")
    state = np.random.get_state()  # noqa: NPY002 (aeon seeds the global generator)
    try:
        mr = MiniRocket(
            n_kernels=int(n_kernels),
            max_dilations_per_kernel=max_dilations_per_kernel,
            random_state=int(seed),
        )
        with warnings.catch_warnings():
            # aeon warns about constant channels (a frozen sensor, a fixed command):
            # they are valid input here and give constant features.
            warnings.filterwarnings("ignore", message=".*very little variation.*")
            mr.fit(x.astype(np.float32))
    finally:
        np.random.set_state(state)  # noqa: NPY002
    n_cpc, chans, dil, nfpd, biases = mr.parameters
    return MiniRocketParams(
        window=int(x.shape[2]),
        n_channels=int(x.shape[1]),
        n_channels_per_combination=np.ascontiguousarray(n_cpc, dtype=np.int32),
        channel_indices=np.ascontiguousarray(chans, dtype=np.int32),
        dilations=np.ascontiguousarray(dil, dtype=np.int32),
        n_features_per_dilation=np.ascontiguousarray(nfpd, dtype=np.int32),
        biases=np.ascontiguousarray(biases, dtype=np.float32),
    )
