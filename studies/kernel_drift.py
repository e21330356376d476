"""Study (not a test): where a run's last bits move when the CPU kernels change.

A second machine differs from this one in the BLAS kernel OpenBLAS picks for its CPU
and in the kernels torch picks by instruction set. Both can be forced here
(``OPENBLAS_CORETYPE``, ``ATEN_CPU_CAPABILITY``), so one machine stands in for
several. This runs ``faultbed run --preset quick`` once per kernel set, each from an
empty cache of its own, then compares every stage's cached artifacts with the native
run's, stage by stage in the order of the pipeline:

* the simulated recordings (train, fault, physical and shift missions);
* each Teacher's fitted files and its scores;
* each Student's arrays (the ridge and the RLS head);
* the figures of ``results.json``.

A stage's cache folder is paired with the native one by its recorded inputs (less
the source hash), so a stage whose key moved with upstream bits is still compared.
Each entry is the largest difference relative to the largest magnitude of the array
it is in. About one minute per kernel set on 2 cores::

    nice .venv/bin/python studies/kernel_drift.py --out studies/results/kernel_drift.json
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

#: The kernel sets: the machine's own, OpenBLAS's oldest x86-64 kernel alone, torch's
#: plain kernels alone, and both (what ``make test-exact`` runs under).
KERNELS = {
    "native": {},
    "blas-prescott": {"OPENBLAS_CORETYPE": "Prescott"},
    "torch-default": {"ATEN_CPU_CAPABILITY": "default"},
    "both": {"OPENBLAS_CORETYPE": "Prescott", "ATEN_CPU_CAPABILITY": "default"},
}
RECORDING_STAGES = ("train-missions", "fault-missions", "physical-missions", "shift-missions")


def _run(name: str, env: dict[str, str], root: Path) -> Path:
    out = root / name
    cmd = [sys.executable, "-m", "faultbed", "run", "--preset", "quick", "-q",
           "--out", str(out / "out"), "--cache", str(out / "cache")]  # fmt: skip
    print(f"{name}: {' '.join(f'{k}={v}' for k, v in env.items()) or 'native'}", flush=True)
    subprocess.run(cmd, env={**os.environ, **env}, check=True, stdout=subprocess.DEVNULL)
    return out


def _by_inputs(cache: Path, stage: str) -> dict[str, Path]:
    out = {}
    for d in sorted((cache / stage).iterdir()) if (cache / stage).is_dir() else []:
        inputs = json.loads((d / "faultbed-cache.json").read_text())["inputs"]
        inputs.pop("src", None)
        out[json.dumps(inputs, sort_keys=True)] = d
    return out


def _arrays(path: Path) -> dict[str, np.ndarray]:
    if path.suffix == ".npz":
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    if path.suffix == ".npy":
        return {"": np.load(path, allow_pickle=False)}
    if path.suffix == ".safetensors":
        from safetensors.numpy import load_file

        return load_file(path)
    return {}


def _json_numbers(a: np.ndarray) -> np.ndarray | None:
    """The numbers of a JSON document stored as bytes (a Student's config)."""
    try:
        doc = json.loads(a.tobytes())
    except ValueError:
        return None
    out: list[float] = []

    def walk(x: object) -> None:
        if isinstance(x, dict):
            for v in x.values():
                walk(v)
        elif isinstance(x, list):
            for v in x:
                walk(v)
        elif isinstance(x, int | float) and not isinstance(x, bool):
            out.append(float(x))

    walk(doc)
    return np.array(out)


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    if a.dtype == np.uint8 and b.dtype == np.uint8:
        na, nb = _json_numbers(a), _json_numbers(b)
        if na is not None and nb is not None and na.shape == nb.shape:
            return float(np.max(np.abs(na - nb) / np.maximum(np.abs(na), 1e-300), initial=0))
    if a.dtype.kind != "f" or a.shape != b.shape or not a.size:
        return 0.0 if np.array_equal(a, b) else float("inf")
    scale = float(np.nanmax(np.abs(a))) or 1.0
    return float(np.nanmax(np.abs(a - b))) / scale


def _stage(a: Path, b: Path, stage: str) -> dict[str, float | int]:
    """Files compared, files whose bytes differ, and the largest relative difference."""
    pa, pb = _by_inputs(a, stage), _by_inputs(b, stage)
    files = differ = 0
    worst = 0.0
    for key in sorted(set(pa) & set(pb)):
        for f in sorted(p for p in pa[key].rglob("*") if p.is_file()):
            if f.name == "faultbed-cache.json" or f.suffix == ".json":
                continue  # timings and paths, not results
            g = pb[key] / f.relative_to(pa[key])
            files += 1
            if f.read_bytes() == g.read_bytes():
                continue
            differ += 1
            xa, xb = _arrays(f), _arrays(g)
            for name, arr in xa.items():
                worst = max(worst, _rel(arr, xb[name]))
    return {"paired": len(set(pa) & set(pb)), "files": files, "differ": differ, "max_rel": worst}


def _results(a: Path, b: Path) -> dict[str, float | int]:
    def leaves(x: object, path: str, out: dict[str, float]) -> None:
        if isinstance(x, dict):
            for k, v in x.items():
                leaves(v, f"{path}.{k}", out)
        elif isinstance(x, list):
            for i, v in enumerate(x):
                leaves(v, f"{path}[{i}]", out)
        elif isinstance(x, int | float) and not isinstance(x, bool):
            out[path] = float(x)

    ra, rb = {}, {}
    leaves(json.loads((a / "out/results.json").read_text()), "", ra)
    leaves(json.loads((b / "out/results.json").read_text()), "", rb)
    skip = (".seconds", ".timings", ".kernels", ".created")
    keys = [k for k in ra if k in rb and not k.startswith(skip)]
    diffs = [abs(ra[k] - rb[k]) for k in keys if not (np.isnan(ra[k]) and np.isnan(rb[k]))]
    vus = [abs(ra[k] - rb[k]) for k in keys if "vus_pr" in k and ra[k] == ra[k]]
    return {
        "values": len(keys),
        "differ": int(sum(d > 0 for d in diffs)),
        "max_abs": max(diffs, default=0.0),
        "max_abs_vus_pr": max(vus, default=0.0),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, required=True, help="JSON file for the table")
    ap.add_argument("--work", type=Path, default=None, help="keep the runs here")
    args = ap.parse_args()
    root = args.work or Path(tempfile.mkdtemp(prefix="kernel-drift-"))
    runs = {
        name: root / name if (root / name / "out/results.json").is_file() else _run(name, env, root)
        for name, env in KERNELS.items()
    }  # a kept --work folder is compared again without rerunning
    base = runs["native"]
    stages = [*RECORDING_STAGES, "teacher", "teacher-scores", "student"]
    table = {}
    for name, run in runs.items():
        if name == "native":
            continue
        row = {s: _stage(base / "cache", run / "cache", s) for s in stages}
        row["results.json"] = _results(base, run)
        table[name] = {"env": KERNELS[name], "stages": row}
        print(f"\n{name}")
        for s, v in row.items():
            print(f"  {s:18s} {v}")
    kernels = json.loads((base / "out/results.json").read_text()).get("kernels")
    args.out.write_text(json.dumps({"native_kernels": kernels, "runs": table}, indent=1) + "\n")
    print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
