"""faultbed.kernels names the kernels a process runs on, so results can be told apart."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

CODE = (
    "import json, sys; from faultbed.kernels import kernel_identity; "
    "'torch' in sys.argv and __import__('torch'); print(json.dumps(kernel_identity()))"
)


def identity(*argv: str, **env: str) -> dict:
    clean = {k: v for k, v in os.environ.items() if k not in env}
    out = subprocess.run(
        [sys.executable, "-c", CODE, *argv],
        env={**clean, **env},
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(out.stdout)


def test_the_openblas_kernel_and_its_override_are_named() -> None:
    # OpenBLAS names its Prescott kernel after the older core it shares (Katmai)
    native, forced = identity(), identity(OPENBLAS_CORETYPE="Prescott")
    kernels = [{b["architecture"] for b in r["blas"] if b["internal_api"] == "openblas"}
               for r in (native, forced)]  # fmt: skip
    assert all(kernels) and kernels[0] != kernels[1], kernels
    got = forced
    assert got["env"]["OPENBLAS_CORETYPE"] == "Prescott"
    assert got["torch"] is None  # not loaded, so not imported to ask


def test_torch_kernels_are_named_when_torch_is_loaded() -> None:
    pytest.importorskip("torch")
    got = identity("torch", ATEN_CPU_CAPABILITY="default")
    assert got["torch"]["cpu_capability"] == "DEFAULT"
    assert got["env"]["ATEN_CPU_CAPABILITY"] == "default"
