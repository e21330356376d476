"""``faultbed export``: a Student's arrays as plain files, or a run's results as CSV.

``--student FILE --out DIR`` writes what an embedded (C, C++, Rust) implementation
of the online Student needs, in formats any of them reads without Python:

- ``manifest.json``: format, version, window L, channels in order, feature count,
  the RLS scalars, the answer mapping, and for every array its file, dtype
  (little-endian), shape and C order;
- one ``.npy`` file per array (a 128-byte-aligned text header, then the raw
  little-endian data) and the same bytes without header as ``.bin``.

``--results RUN_DIR --out DIR`` writes the run's tables as CSV: ``methods.csv`` (one
row per Teacher and method) and ``curves.csv`` (cumulative VUS-PR per method and its
twin, every evaluation step).
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import click
import numpy as np

from detector.cli.common import echo, ensure_writable_dir, quiet_option

COMPUTATION = (
    "per sample s (C,): z = (s - scaler_mean) / scaler_scale, a non-finite z_c holds its "
    "last finite value (0 before any); the newest L rows of z feed MiniRocket "
    "(aeon layout: n_channels_per_combination, channel_indices, dilations, "
    "n_features_per_dilation, biases; kernels = the 84 combinations of 3 of 9 "
    "positions weighted 2, others -1); x = [features, 1]; score = x . w; "
    "uncertainty = sigma2 * x' P x; an operator answer v in [0, 1] gives the target "
    "y = answer_scale[0] + v * (answer_scale[1] - answer_scale[0]) and the RLS update "
    "of models/rls.py (forgetting lam, bounded P: P = (1 - eta) P + eta p0 I, "
    "eta = kappa (1 - lam) / (kappa - lam))."
)


def export_student(path: Path, out: Path) -> Path:
    """Write a Student's arrays and manifest into ``out``; returns the manifest path.

    Raises
    ------
    OSError, ValueError
        When the Student file cannot be read or is not a valid Student.
    """
    from models.student import Student

    s = Student.load(path)
    arrays = {
        "scaler_mean": s.scaler.mean,
        "scaler_scale": s.scaler.scale,
        **{
            k.replace("minirocket.", "minirocket_"): v
            for k, v in s.minirocket.to_arrays().items()
            if k not in ("minirocket.window", "minirocket.n_channels")
        },
        "w": s.head.w,
        "P": s.head.P,
        "answer_scale": s.answer_scale,
    }
    out = ensure_writable_dir(out)
    entries = {}
    for name, a in arrays.items():
        a = np.ascontiguousarray(a)
        a = a.astype(a.dtype.newbyteorder("<"), copy=False)
        buf = io.BytesIO()
        np.save(buf, a, allow_pickle=False)
        (out / f"{name}.npy").write_bytes(buf.getvalue())
        (out / f"{name}.bin").write_bytes(a.tobytes(order="C"))
        entries[name] = {
            "npy": f"{name}.npy",
            "bin": f"{name}.bin",
            "dtype": a.dtype.str,
            "shape": list(a.shape),
            "order": "C",
        }
    h = s.head
    manifest = {
        "format": "faultbed.student.export",
        "version": 1,
        "source": str(path),
        "window": s.config.window,
        "channels": list(s.channels),
        "n_features": s.n_features,
        "rls": {
            "lam": h.lam,
            "sigma2": h.sigma2,
            "beta": h.beta,
            "p0": h.p0,
            "kappa": h.kappa,
            "eta": h.eta,
        },
        "config": s.config.to_dict(),
        "arrays": entries,
        "computation": COMPUTATION,
    }
    target = out / "manifest.json"
    target.write_text(json.dumps(manifest, indent=1))
    return target


def export_results(run_dir: Path, out: Path) -> list[Path]:
    """Write ``methods.csv`` and ``curves.csv`` from a run's ``results.json``."""
    from detector.pipeline import results_json

    res = results_json(Path(run_dir) / "results.json")
    out = ensure_writable_dir(out)
    m_path, c_path = out / "methods.csv", out / "curves.csv"
    with open(m_path, "w", newline="") as f:
        wr = csv.writer(f)
        wr.writerow(
            [
                "teacher",
                "method",
                "vus_pr",
                "vus_pr_twin",
                "separation",
                "win_rate",
                "constant",
                "interventions",
            ]
        )
        for kind, r in res["teachers"].items():
            for key, m in r["methods"].items():
                wr.writerow(
                    [
                        kind,
                        key,
                        m["final"],
                        m["twin"],
                        m["separation"],
                        m.get("win_rate"),
                        r["constant"]["final"],
                        m["interventions"],
                    ]
                )
    with open(c_path, "w", newline="") as f:
        wr = csv.writer(f)
        cols, series = ["step"], []
        for kind, r in res["teachers"].items():
            for key, m in r["methods"].items():
                cols += [f"{kind}.{key}", f"{kind}.{key}.twin"]
                series += [m["curve"], m["twin_curve"]]
            cols.append(f"{kind}.constant")
            series.append(r["constant"]["curve"])
        wr.writerow(cols)
        for i, step in enumerate(res["curve_steps"]):
            wr.writerow([step] + ["" if s[i] is None else s[i] for s in series])
    return [m_path, c_path]


@click.command(name="export")
@click.option(
    "--student",
    "student",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="A Student .npz file to export as plain arrays.",
)
@click.option(
    "--results",
    "results",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="A run directory (with results.json) to export as CSV.",
)
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    required=True,
    help="Directory to write into (created).",
)
@quiet_option
def command(student: Path | None, results: Path | None, out: Path, quiet: bool) -> None:
    """Export a Student's arrays for use outside Python, or a run's results as CSV."""
    if (student is None) == (results is None):
        raise click.UsageError("give exactly one of --student FILE or --results RUN_DIR")
    if student is not None:
        if not student.is_file():
            raise OSError(f"{student}: no such Student file")
        path = export_student(student, out)
        echo(f"exported {student} -> {out}", quiet=quiet)
        click.echo(str(path))
    else:
        for p in export_results(results, out):
            click.echo(str(p))
