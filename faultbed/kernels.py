"""Which numerical kernels this process runs on, so that two results can be told apart.

A figure's last digits depend on more than the seed: OpenBLAS picks a kernel for the
CPU it finds (or the one ``OPENBLAS_CORETYPE`` names), and torch picks its CPU kernels
by the instruction set (or ``ATEN_CPU_CAPABILITY``). The same seed gives the same
bytes on one machine; on another, the sums are taken in another order and the last
bits move (README, "Reproducing the figures on another machine"). ``faultbed run``
writes :func:`kernel_identity` into ``results.json``.

torch is reported only when something has imported it already: asking would import
it, and the online runtime never does. This module imports nothing of faultbed's.

Examples
--------
>>> ident = kernel_identity()
>>> sorted(ident)
['blas', 'cpu', 'env', 'numpy', 'torch']
>>> all(lib["internal_api"] for lib in ident["blas"])
True
"""

from __future__ import annotations

import os
import platform
import sys
from typing import Any

__all__ = ["KERNEL_ENV", "cpu_model", "kernel_identity"]

#: Environment variables that change which kernels run (or how many threads).
KERNEL_ENV = (
    "OPENBLAS_CORETYPE",
    "OPENBLAS_NUM_THREADS",
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
    "ATEN_CPU_CAPABILITY",
)


def cpu_model() -> str:
    """The CPU model name from /proc/cpuinfo (Linux), else the platform's string."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def kernel_identity() -> dict[str, Any]:
    """The CPU, numpy's version, every loaded BLAS (library, version, the kernel it
    chose, its threading), torch's CPU capability if torch is loaded, and the
    environment variables that steer them.

    Returns
    -------
    dict
        ``cpu``, ``numpy``, ``blas`` (a list, one entry per loaded library: numpy
        and scipy each bundle their own OpenBLAS), ``torch`` (``None`` when not
        loaded) and ``env`` (only the variables that are set).
    """
    import numpy as np
    from threadpoolctl import threadpool_info

    blas = [
        {
            "internal_api": lib.get("internal_api", ""),
            "version": lib.get("version") or "",
            "architecture": lib.get("architecture") or "",
            "threading_layer": lib.get("threading_layer") or "",
            "num_threads": lib.get("num_threads"),
            "library": os.path.basename(lib.get("filepath", "")),
        }
        for lib in threadpool_info()
        if lib.get("user_api") == "blas"
    ]
    torch_info = None
    torch = sys.modules.get("torch")
    if torch is not None:
        try:
            capability = torch.backends.cpu.get_cpu_capability()
        except Exception:  # an old or partial torch: the version still tells a lot
            capability = "unknown"
        torch_info = {
            "version": str(torch.__version__),
            "cpu_capability": capability,
            "num_threads": int(torch.get_num_threads()),
        }
    return {
        "cpu": cpu_model(),
        "numpy": np.__version__,
        "blas": blas,
        "torch": torch_info,
        "env": {k: os.environ[k] for k in KERNEL_ENV if k in os.environ},
    }
