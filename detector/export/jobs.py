"""The export jobs behind ``faultbed export`` (the verb only parses and prints).

- :func:`export_rosbags`, :func:`export_csvs`, :func:`export_tsb_ad`: recordings for
  other tools, one output per recording; everything is checked before anything is
  written, each output is written under a temporary name and renamed when complete,
  and an existing output is refused unless ``force``;
- :func:`export_student`: a Student's arrays and manifest for an embedded
  implementation (``.npy`` and raw ``.bin`` per array, ``manifest.json``);
- :func:`export_results`: a run's ``results.json`` as CSV tables.

The formats are described in docs/export.md.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
from faultbed.detector.console import echo, progress
from faultbed.models.extras import MissingExtra

from faultbed.files import atomic_path, ensure_writable_dir, write_bytes, write_text

#: the version of the export manifest (CHANGELOG.md)
EXPORT_VERSION = 1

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
    from faultbed.models.student import Student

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
        write_bytes(out / f"{name}.npy", buf.getvalue(), durable=False)
        write_bytes(out / f"{name}.bin", a.tobytes(order="C"), durable=False)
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
        "version": EXPORT_VERSION,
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
    # the manifest is written last: a folder with a manifest holds every array it names
    return write_text(out / "manifest.json", json.dumps(manifest, indent=1))


def export_results(run_dir: Path, out: Path) -> list[Path]:
    """Write a run's ``results.json`` as CSV tables.

    ``methods.csv``: per Teacher and method, the mean and 95 % interval over test
    seeds of VUS-PR and of VUS-PR on the twins, and the mean answered questions;
    ``per_seed.csv``: the same figures seed by seed; ``curves.csv``: the mean
    cumulative VUS-PR of each method, every ``eval_every`` scored steps.
    """
    from faultbed.detector.pipeline.run import results_json

    res = results_json(Path(run_dir) / "results.json")
    out = ensure_writable_dir(out)
    m_path, p_path, c_path = out / "methods.csv", out / "per_seed.csv", out / "curves.csv"
    with atomic_path(m_path) as tmp, open(tmp, "w", newline="") as f:
        wr = csv.writer(f)
        head = ["teacher", "method", "seeds", "vus_pr", "vus_pr_lo", "vus_pr_hi"]
        wr.writerow([*head, "twin_vus_pr", "twin_lo", "twin_hi", "answered", "twin_asked"])
        for kind, r in res["teachers"].items():
            for key, m in r["summary"]["methods"].items():
                v, t = m["vus_pr"], m["twin_vus_pr"]
                wr.writerow(
                    [
                        kind,
                        key,
                        v["n"],
                        v["mean"],
                        v["lo"],
                        v["hi"],
                        t["mean"],
                        t["lo"],
                        t["hi"],
                        m["answered"]["mean"],
                        m["twin_asked"]["mean"],
                    ]
                )
    with atomic_path(p_path) as tmp, open(tmp, "w", newline="") as f:
        wr = csv.writer(f)
        wr.writerow(
            [
                "teacher",
                "seed",
                "method",
                "vus_pr",
                "twin_vus_pr",
                "mission_mean",
                "asked",
                "answered",
                "dropped",
                "twin_asked",
            ]
        )
        for kind, r in res["teachers"].items():
            for seed, ps in zip(r.get("test_seeds", []), r["per_seed"], strict=False):
                for key, m in ps["methods"].items():
                    wr.writerow(
                        [
                            kind,
                            seed,
                            key,
                            m["vus_pr"],
                            m["twin_vus_pr"],
                            m["mission_mean"],
                            m["asked"],
                            m["answered"],
                            m["dropped"],
                            m["twin_asked"],
                        ]
                    )
    with atomic_path(c_path) as tmp, open(tmp, "w", newline="") as f:
        wr = csv.writer(f)
        cols, series = ["scored_steps"], []
        for kind, r in res["teachers"].items():
            for key, m in r["summary"]["methods"].items():
                if "curve_mean" in m:
                    cols.append(f"{kind}.{key}")
                    series.append(m["curve_mean"])
        wr.writerow(cols)
        every = int(res.get("eval_every", 500))
        for i in range(max((len(x) for x in series), default=0)):
            row = [(i + 1) * every]
            row += ["" if i >= len(x) or x[i] is None else x[i] for x in series]
            wr.writerow(row)
    return [m_path, p_path, c_path]


def export_many(
    files: tuple[Path, ...],
    out: Path,
    target: Callable[[Path], Path],
    write: Callable[[Path, Path], None],
    *,
    force: bool,
    quiet: bool,
    what: str,
    on_written: Callable[[Path], None] | None = None,
) -> list[Path]:
    """Shared loop of the recording exports: check everything first, then write each.

    ``on_written`` is called with each output as soon as it is complete (the verb
    prints it, so a long export shows its files as they come).
    """
    from faultbed.detector.export.files import check_inputs, check_targets

    check_inputs(list(files))
    out = ensure_writable_dir(out)
    targets = [out / target(f).name for f in files]
    check_targets(targets, list(files), force)
    written = []
    for f, tgt in progress(
        zip(files, targets, strict=True), total=len(files), desc=what, quiet=quiet or len(files) < 2
    ):
        write(f, tgt)
        written.append(tgt)
        if on_written is not None:
            on_written(tgt)
    echo(f"exported {len(written)} recording(s) -> {out}", quiet=quiet)
    return written


def export_rosbags(
    files: list[Path],
    out: Path,
    *,
    origin: tuple[float, float, float] | None = None,
    epoch_ns: int | None = None,
    force: bool = False,
    quiet: bool = True,
    on_written: Callable[[Path], None] | None = None,
) -> list[Path]:
    """Export recordings as ROS 2 bag folders ``out/<stem>/``; returns their paths."""
    from faultbed.detector.export import rosbag

    try:
        rosbag.load_rosbags()
    except ImportError as exc:
        raise MissingExtra(str(exc)) from None
    from faultbed.detector.export.files import atomic_dir
    from faultbed.scenarios.recording import Recording

    origin = origin if origin is not None else rosbag.DEFAULT_ORIGIN
    epoch_ns = epoch_ns if epoch_ns is not None else rosbag.DEFAULT_EPOCH_NS

    def write(src: Path, tgt: Path) -> None:
        from tqdm.autonotebook import tqdm

        rec = Recording.read(src)
        # One file: a bar over its samples (long missions take minutes); several: the
        # bar over files is enough.
        with (
            tqdm(
                total=rec.n_samples, desc=src.name, disable=quiet or len(files) > 1, leave=False
            ) as bar,
            atomic_dir(tgt) as tmp,
        ):
            rosbag.write_rosbag(
                rec, tmp, origin=origin, epoch_ns=epoch_ns, source=src.name, on_progress=bar.update
            )

    return export_many(
        tuple(files),
        out,
        lambda f: Path(f.stem),
        write,
        force=force,
        quiet=quiet,
        what="rosbag",
        on_written=on_written,
    )


def export_csvs(
    files: list[Path],
    out: Path,
    *,
    force: bool = False,
    quiet: bool = True,
    on_written: Callable[[Path], None] | None = None,
) -> list[Path]:
    """Export recordings as ``out/<stem>.csv`` plus ``out/<stem>.meta.json``."""
    from faultbed.detector.export.files import check_inputs, check_targets
    from faultbed.detector.export.tables import metadata_json, write_csv
    from faultbed.scenarios.recording import Recording

    check_inputs(list(files))
    sidecars = [Path(out) / f"{Path(f).stem}.meta.json" for f in files]
    check_targets(sidecars, list(files), force)

    def write(src: Path, tgt: Path) -> None:
        rec = Recording.read(src)
        # The CSV is written first and renamed last, so a CSV is never there without
        # its sidecar.
        with atomic_path(tgt) as tmp:
            write_csv(rec, tmp)
            with atomic_path(tgt.with_suffix(".meta.json")) as tmp_meta:
                tmp_meta.write_text(metadata_json(rec, src.name), encoding="utf-8")

    return export_many(
        tuple(files),
        out,
        lambda f: Path(f"{f.stem}.csv"),
        write,
        force=force,
        quiet=quiet,
        what="csv",
        on_written=on_written,
    )


def export_tsb_ad(
    files: list[Path],
    out: Path,
    *,
    force: bool = False,
    quiet: bool = True,
    on_written: Callable[[Path], None] | None = None,
) -> list[Path]:
    """Export recordings in TSB-AD's layout as ``out/<stem>_tr_<N>_1st_<M>.csv``."""
    from faultbed.detector.export.files import check_inputs
    from faultbed.detector.export.tables import tsb_ad_name, write_tsb_ad
    from faultbed.scenarios.recording import Recording

    # The name depends on the labels, so each recording is read once up front; only
    # the label vector is kept.
    check_inputs(list(files))
    names = {Path(f): tsb_ad_name(Path(f).stem, Recording.read(f).label) for f in files}

    def write(src: Path, tgt: Path) -> None:
        with atomic_path(tgt) as tmp:
            write_tsb_ad(Recording.read(src), tmp)

    return export_many(
        tuple(files),
        out,
        lambda f: Path(names[Path(f)]),
        write,
        force=force,
        quiet=quiet,
        what="tsb-ad",
        on_written=on_written,
    )
