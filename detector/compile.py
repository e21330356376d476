"""Compile faultbed's Numba kernels once, into the Numba cache, ahead of first use.

Every kernel is ``@njit(cache=True)``: the first process that calls it compiles it
(about a minute for all of them, with aeon's MiniRocket, which fits the parameters)
and writes the machine code to ``NUMBA_CACHE_DIR``; later processes load it in
milliseconds. ``make install`` runs this module, so that neither the first
``faultbed run`` nor each of the test suite's worker processes pays that minute.

Run it as ``python -m faultbed.detector.compile`` (``NUMBA_CACHE_DIR`` as for the runs
that should find the cache; the Makefile sets ``.cache/numba``). It compiles by
calling every kernel on small inputs with the argument types the package uses.
"""

from __future__ import annotations

import sys
import time

import numpy as np

__all__ = ["compile_kernels"]


def compile_kernels(seed: int = 0) -> float:
    """Call every Numba kernel of faultbed once; returns the seconds taken.

    A tiny Student (MiniRocket fitted by aeon, level features, an RLS head) is fitted
    on random series and run over a stream through the online detector, in float64
    as the recordings are, so the cache holds the signatures a run and the tests look
    up.
    """
    from faultbed.detector.online.detector import OnlineDetector
    from faultbed.models.minirocket import fit_minirocket, stack_windows
    from faultbed.models.minirocket.transform import transform_at_ends, transform_windows
    from faultbed.models.student import Student, StudentConfig
    from faultbed.models.uncertainty import StreamingUncertainty

    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    x = np.cumsum(rng.normal(size=(400, 3)), axis=0)
    ends = np.arange(49, x.shape[0], 7)
    params = fit_minirocket(stack_windows(x, ends, 50), 84, seed=seed)
    transform_at_ends(params, x, ends)
    transform_windows(params, stack_windows(x, ends, 50))
    stream = params.stream()
    for row in x[:60]:
        stream.push(row)
    # aeon's own transform: the reference the tests pin the kernels to (one path for a
    # single channel, one for several)
    from aeon.transformations.collection.convolution_based import MiniRocket

    for c in (1, 3):
        w = stack_windows(x[:, :c], ends, 50)
        MiniRocket(n_kernels=84, random_state=seed).fit(w).transform(w)
    cfg = StudentConfig(window=50, n_kernels=84, stride=2, fit_windows=64, channels=("a", "b", "c"))
    y = np.abs(x[:, 1])
    student = Student.fit([x], [y], [np.ones(len(y))], cfg, seed=seed)
    f = student.stream_features(x)
    unc = StreamingUncertainty(student.head)
    for row in f[np.isfinite(f).all(axis=1)][:3]:
        unc(row.astype(np.float64))
    det = OnlineDetector(student, "uncertainty", tau=0.01)
    x[60, 1] = np.nan  # the hold-last kernel's fill branch
    for row in x[:120]:
        det.step(row)
    return time.perf_counter() - t0


if __name__ == "__main__":
    seconds = compile_kernels()
    print(f"faultbed: Numba kernels compiled and cached in {seconds:.0f} s", file=sys.stderr)
