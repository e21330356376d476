"""``faultbed eval``: any detector, or scores computed elsewhere, on a built dataset.

The detector protocol (docs/benchmark-your-detector.md)::

    class MyDetector:
        causal = True                 # a step's score uses only it and earlier steps
        def fit(self, recordings): ...          # nominal training recordings
        def score(self, recording) -> array:    # (T,) one score per step, higher = worse

Optional attributes: ``name`` (the leaderboard's row) and ``warmup`` (steps at the
start of a recording without a score, NaN allowed there; default 1). Recordings are
:class:`faultbed.scenarios.recording.Recording` objects with the ground truth removed (label
zero, no fault names, no scenario in the metadata), so a detector cannot peek.

The evaluation is ``faultbed run``'s (:mod:`faultbed.detector.evaluation.protocol`,
:mod:`faultbed.detector.evaluation.stats`):

- the test split's missions of one scenario seed are one stream (missions in
  manifest order, each starting afresh), their fault-free twins the twin stream;
- scored steps: every mission's steps past the largest ``warmup`` of the detectors
  evaluated together (the same steps for every row, the constant score's included);
- VUS-PR pooled and per mission, against the twins, per fault kind;
- alarm threshold: the 99.9 % quantile
(:data:`faultbed.detector.evaluation.protocol.ALARM_QUANTILE`) of
  the detector's scores on the validation split's fault-free recordings (nominal
  missions and twins), fixed before any test recording is scored; detection delay
  and false alarms per hour on the twins follow
  (:func:`faultbed.detector.evaluation.protocol.alarm_metrics`);
- every figure is a mean over test seeds with a 95 % t interval
  (:func:`faultbed.detector.evaluation.stats.mean_ci`); "above twin" is the paired difference
  (:func:`faultbed.detector.evaluation.stats.claim`);
- the suite's shifted test recordings (a ``condition``, docs/datasets.md) stay out of
  those figures: per condition, false alarms per hour on the shifted twins and the
  AUROC against the twin per fault kind, against the same seeds unshifted
  (:mod:`faultbed.detector.evaluation.shift`, ``faultbed run``'s shift axis).

Scores from elsewhere (``--scores DIR``): one file per recording, named by the
recording's file stem: ``DIR/<stem>.npy`` (a 1-D float array) or ``DIR/<stem>.csv``
(one column, one row per step, an optional header line); for every validation and
test recording of the dataset.
"""

from __future__ import annotations

import importlib
import json
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from faultbed.detector.evaluation.protocol import (
    ALARM_QUANTILE,
    group_by_kind,
    method_metrics,
)
from faultbed.detector.evaluation.stats import claim, figure_ci, format_ci
from faultbed.detector.evaluation.streams import SeedStream
from faultbed.detector.pipeline.dataset import Dataset, load_dataset

__all__ = ["Leaderboard", "ScoreFiles", "evaluate", "load_detector"]

_ROW_FIELDS = (
    "vus_pr",
    "twin_vus_pr",
    "mission_mean",
    "mission_mean_twin",
    "vus_pr_observable",
    "twin_vus_pr_observable",
)
_ALARM_FIELDS = ("detected", "delay_s", "false_alarms_per_h")


# ---------------------------------------------------------------------------- inputs
def load_detector(spec: str, **options: Any) -> Any:
    """Import ``module:Class`` and instantiate it (``options`` to its constructor).

    Raises
    ------
    ValueError
        A malformed spec, a module or class that does not exist, or a class without
        ``fit``, ``score`` and a boolean ``causal``.
    """
    if spec.count(":") != 1 or not all(spec.split(":")):
        raise ValueError(f"--detector {spec!r}: expected module:Class")
    mod, cls = spec.split(":")
    try:
        module = importlib.import_module(mod)
    except ImportError as exc:
        from faultbed.models.extras import MissingExtra

        if isinstance(exc, MissingExtra):
            raise
        raise ValueError(f"--detector {spec!r}: cannot import {mod} ({exc})") from None
    obj = getattr(module, cls, None)
    if obj is None:
        raise ValueError(f"--detector {spec!r}: {mod} has no {cls}")
    det = obj(**options)
    check_detector(det, spec)
    if not getattr(det, "name", None):
        det.name = cls
    return det


def check_detector(det: Any, what: str) -> None:
    """ValueError naming ``what`` unless ``det`` follows the protocol."""
    for m in ("fit", "score"):
        if not callable(getattr(det, m, None)):
            raise ValueError(f"detector {what}: has no {m}() method")
    if not isinstance(getattr(det, "causal", None), bool):
        raise ValueError(f"detector {what}: must declare causal = True or False")


class ScoreFiles:
    """Scores computed elsewhere: ``DIR/<recording stem>.npy`` or ``.csv`` (module notes)."""

    causal = False  # unknown: reported as not causal

    def __init__(self, directory: str | Path, name: str | None = None) -> None:
        self.directory = Path(directory)
        if not self.directory.is_dir():
            raise OSError(f"--scores {self.directory}: no such folder")
        self.name = name or f"scores from {self.directory.name}"

    def fit(self, recordings: Sequence[Any]) -> ScoreFiles:
        """Nothing to fit."""
        return self

    def score(self, recording: Any) -> np.ndarray:
        """The stored scores of the recording (``meta["file_stem"]``)."""
        stem = recording.meta["file_stem"]
        npy, csv = self.directory / f"{stem}.npy", self.directory / f"{stem}.csv"
        if npy.is_file():
            try:
                s = np.load(npy, allow_pickle=False)
            except (ValueError, OSError) as exc:
                raise ValueError(f"{npy}: not a readable .npy array ({exc})") from None
        elif csv.is_file():
            s = _read_csv(csv)
        else:
            raise OSError(f"{npy}: missing (scores for {stem}; or {csv.name})")
        s = np.asarray(s)
        if s.ndim == 2 and s.shape[1] == 1:
            s = s[:, 0]
        if s.ndim != 1 or not np.issubdtype(s.dtype, np.number):
            raise ValueError(f"{npy if npy.is_file() else csv}: expected one number per step")
        return s.astype(np.float64)


def _read_csv(path: Path) -> np.ndarray:
    lines = path.read_text("utf-8").splitlines()
    vals = []
    for i, line in enumerate(lines):
        text = line.strip()
        if not text:
            continue
        try:
            vals.append(float(text))
        except ValueError:
            if i == 0:  # a header
                continue
            raise ValueError(f"{path}: line {i + 1}: {text[:40]!r} is not a number") from None
    return np.asarray(vals, dtype=np.float64)


def _blind(rec: Any, entry: Mapping[str, Any]) -> Any:
    """The recording without its ground truth (labels, fault names, scenario)."""
    from faultbed.scenarios.recording import Recording

    n = rec.n_samples
    meta = {
        "sample_rate_hz": rec.sample_rate_hz,
        "channels": rec.meta.get("channels", []),
        "file_stem": Path(entry["file"]).stem,
    }
    return Recording(rec.t, rec.data, rec.channels, np.zeros(n, np.int8), [""] * n, meta)


# ---------------------------------------------------------------------------- result
@dataclass
class Leaderboard:
    """The evaluation of every detector: JSON-ready rows and the per-seed details."""

    dataset: str
    rows: list[dict[str, Any]]
    info: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """The leaderboard as written to ``leaderboard.json``."""
        return {"dataset": self.dataset, **self.info, "rows": self.rows}

    def markdown(self) -> str:
        """The leaderboard table (mean and 95 % interval over test seeds)."""
        n = self.info.get("n_seeds", 0)
        out = [
            f"# Leaderboard: {self.dataset}",
            "",
            f"{n} test seeds; mean [95 % interval]. VUS-PR pooled over each seed's "
            "stream; twin = the same detector on the fault-free twins (scored against "
            "the faulty stream's labels); above twin: paired difference's verdict. "
            f"Alarms at the {ALARM_QUANTILE:.1%} quantile of the validation split's "
            "fault-free scores.",
            "",
            "| rank | detector | causal | VUS-PR | twin VUS-PR | above twin | mission mean "
            "| detected | delay (s) | false alarms / h |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        # The constant score is the chance level every detector must beat: a reference
        # row after the ranked ones, not a competitor with a rank.
        ranked = [r for r in self.rows if not r.get("constant")]
        reference = [r for r in self.rows if r.get("constant")]
        for i, r in enumerate([*ranked, *reference], 1):
            c = r["causal"] if r["causal_check"] != "failed" else f"{r['causal']} (check failed)"
            name = r["name"].replace("|", "\\|")  # a name may hold the table's separator
            rank, name = (i, name) if not r.get("constant") else ("ref", f"*{name}*")
            out.append(
                f"| {rank} | {name} | {c} | {_ci(r['vus_pr'])} | {_ci(r['twin_vus_pr'])} | "
                f"{r['above_twin']['verdict']} | {_ci(r['mission_mean'])} | "
                f"{_ci(r['detected'])} | {_ci(r['delay_s'], 1)} | "
                f"{_ci(r['false_alarms_per_h'], 1)} |"
            )
        if reference:
            out += ["", f"*{reference[0]['name']}*: the reference (chance level of the "
                    "fault share), not ranked."]  # fmt: skip
        kinds = sorted({k for r in self.rows for k in r["per_kind"]})
        if kinds:
            out += ["", "## VUS-PR per fault kind (mission mean)", ""]
            out.append("| detector | " + " | ".join(kinds) + " |")
            out.append("|---|" + "---|" * len(kinds))
            for r in [*ranked, *reference]:
                cells = [_ci(r["per_kind"].get(k, {}).get("vus_pr", {})) for k in kinds]
                out.append(
                    f"| {r['name'].replace('|', chr(92) + '|')} | " + " | ".join(cells) + " |"
                )
        shift = self.info.get("shift")
        if shift and shift["summary"]:
            out += ["", *_shift_lines(shift)]
        return "\n".join(out) + "\n"

    def write(self, out: str | Path) -> dict[str, Path]:
        """Write ``leaderboard.md``, ``leaderboard.json`` and ``leaderboard.png``."""
        from faultbed.files import write_bytes

        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        paths = {
            "markdown": out / "leaderboard.md",
            "json": out / "leaderboard.json",
            "figure": out / "leaderboard.png",
        }
        write_bytes(paths["markdown"], self.markdown().encode())
        text = json.dumps(_finite(self.to_dict()), indent=1)
        write_bytes(paths["json"], text.encode())
        _figure(self, paths["figure"])
        return paths


def _shift_lines(shift: Mapping[str, Any]) -> list[str]:
    """The leaderboard's nominal-shift section (markdown lines), in the report's
    columns (:func:`faultbed.detector.evaluation.report.shift_cells`)."""
    from faultbed.detector.evaluation.report import SHIFT_COLUMNS, SHIFT_FIGURES, shift_cells

    S = shift["summary"]
    kinds = sorted({k for c in S.values() for d in c.values() for k in d["auroc"]})
    header = ["condition", "detector", *SHIFT_COLUMNS, *(f"AUROC {k}" for k in kinds)]
    out = [
        "## Nominal shift",
        "",
        f"The test missions of {len(shift['seeds'])} seed(s) under each shifted condition "
        f"of the suite, against the same seeds unshifted ('reference'). {SHIFT_FIGURES}",
        "",
        "| " + " | ".join(header) + " |",
        "|" + "---|" * len(header),
    ]
    for cond, dets in S.items():
        for i, (det, d) in enumerate(dets.items()):
            cells = [cond if i == 0 else "", det.replace("|", "\\|"), *shift_cells(d, kinds, _ci)]
            out.append("| " + " | ".join(cells) + " |")
    return out


def _ci(d: Mapping[str, float], digits: int = 3) -> str:
    text = format_ci(d, digits)
    return "-" if text == "n/a" else text


def _finite(x: Any) -> Any:
    """NaN / inf become null (strict JSON)."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_finite(v) for v in x]
    return x


def _figure(board: Leaderboard, path: Path) -> None:
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from faultbed.files import write_bytes

    # the constant score is drawn as a reference line, not as a bar among the detectors
    rows = [r for r in board.rows if not r.get("constant")]
    ref = next((r for r in board.rows if r.get("constant")), None)
    kinds = sorted({k for r in board.rows for k in r["per_kind"]})
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 0.5 * len(rows) + 2.5), width_ratios=[1, 2])
    y = np.arange(len(rows))[::-1]

    def err(d: Mapping[str, float]) -> list[float]:
        m, lo, hi = (d.get(k, np.nan) for k in ("mean", "lo", "hi"))
        return [m - lo if np.isfinite(lo) else 0.0, hi - m if np.isfinite(hi) else 0.0]

    means = [r["vus_pr"]["mean"] for r in rows]
    a.barh(y, means, xerr=np.array([err(r["vus_pr"]) for r in rows]).T, color="C0", label="faulty")
    a.plot([r["twin_vus_pr"]["mean"] for r in rows], y, "k|", ms=14, mew=2, label="twin")
    if ref is not None:
        a.axvline(ref["vus_pr"]["mean"], color="0.4", ls="--", lw=1, label=ref["name"])
    a.set_yticks(y, [r["name"] for r in rows])
    a.set_xlabel("VUS-PR (mean, 95 % interval over seeds)")
    a.set_xlim(0, 1)
    a.legend(loc="lower right", fontsize=8)
    if kinds:
        w = 0.8 / max(len(rows), 1)
        x = np.arange(len(kinds))
        for i, r in enumerate(rows):
            v = [r["per_kind"].get(k, {}).get("vus_pr", {}).get("mean", np.nan) for k in kinds]
            b.bar(x + i * w, v, w, label=r["name"])
        if ref is not None:
            v = [ref["per_kind"].get(k, {}).get("vus_pr", {}).get("mean", np.nan) for k in kinds]
            b.hlines(v, x - w / 2, x + 0.8 - w / 2, colors="0.4", linestyles="--", lw=1,
                     label=ref["name"])  # fmt: skip
        b.set_xticks(x + 0.4 - w / 2, kinds, rotation=30, ha="right", fontsize=8)
        b.set_ylabel("VUS-PR per fault kind (mission mean)")
        b.set_ylim(0, 1)
        b.legend(fontsize=7)
    fig.suptitle(f"faultbed eval: {board.dataset}")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    write_bytes(path, buf.getvalue())


# ---------------------------------------------------------------------------- evaluate
def evaluate(
    dataset: str | Path | Dataset,
    detectors: Sequence[Any],
    *,
    out: str | Path | None = None,
    say: Any = None,
) -> Leaderboard:
    """Fit and score every detector on ``dataset``; the leaderboard (written to ``out``).

    Parameters
    ----------
    dataset : path or Dataset
        A folder written by ``faultbed dataset build``.
    detectors : sequence
        Detector objects (module notes), :class:`ScoreFiles` for scores from files,
        or ``"module:Class"`` strings.
    out : path, optional
        Where ``leaderboard.md`` / ``.json`` / ``.png`` go.

    Raises
    ------
    ValueError, OSError
        A bad dataset or detector; scores of the wrong length or non-finite on
        scored steps (the message names the detector and the recording).
    """
    from faultbed.scenarios.recording import Recording

    say = say or (lambda s: None)
    ds = dataset if isinstance(dataset, Dataset) else load_dataset(dataset)
    dets = [load_detector(d) if isinstance(d, str) else d for d in detectors]
    if not dets:
        raise ValueError("eval: no detector given (--detector or --scores)")
    for d in dets:
        check_detector(d, getattr(d, "name", None) or type(d).__name__)
        if not getattr(d, "name", None):
            d.name = type(d).__name__
    names = [d.name for d in dets]
    for nm in names:
        if names.count(nm) > 1:
            raise ValueError(f"eval: two detectors are both named {nm!r}; give them names")
    train_e = ds.split("train")
    val_e = [e for e in ds.split("validation") if e["label"]["fault_steps"] == 0]
    # the suite's nominal shifts (a test group's `condition`): their own axis, never
    # pooled into the leaderboard's figures
    test_e = ds.split("test", twins=False, shifted=False)
    shifted: dict[str, list[Mapping[str, Any]]] = {}
    for e in ds.split("test", twins=False, shifted=True):
        shifted.setdefault(e["condition"], []).append(e)
    if not train_e or not test_e:
        raise ValueError(f"{ds.root}: the dataset needs train and (unshifted) test recordings")
    if not val_e:
        raise ValueError(f"{ds.root}: no fault-free validation recording for the thresholds")

    def read(e: Mapping[str, Any]) -> Any:
        return Recording.read(ds.path(e))

    by_file = {e["file"]: e for e in ds.entries}

    def seed_stream(entries: Sequence[Mapping[str, Any]], s: int) -> tuple[Any, tuple]:
        fe = [e for e in entries if e["seed"] == s]
        te = [by_file[e["twin_file"]] if e["twin_file"] else e for e in fe]
        faulty, twins = [read(e) for e in fe], [read(e) for e in te]
        st = SeedStream.from_recordings(
            faulty,
            twins,
            [e["mission"] or e["scenario"] for e in fe],
            [e["faults"] for e in fe],
        )
        blind = (
            [_blind(r, e) for r, e in zip(faulty, fe, strict=True)],
            [_blind(r, e) for r, e in zip(twins, te, strict=True)],
        )
        return st, blind

    seeds = sorted({e["seed"] for e in test_e})
    streams, blinds = [], []
    for s in seeds:
        st, blind = seed_stream(test_e, s)
        streams.append((s, st))
        blinds.append(blind)
    # each shift against the unshifted missions of the same seeds (the reference)
    shift_seeds = sorted(
        set(seeds).intersection(*({e["seed"] for e in g} for g in shifted.values()))
    )
    if shifted and not shift_seeds:
        raise ValueError(
            f"{ds.root}: the shifted test recordings ({', '.join(shifted)}) share no seed "
            "with the unshifted ones, their reference"
        )
    shift_streams = {(c, s): seed_stream(g, s) for c, g in shifted.items() for s in shift_seeds}
    train = [_blind(read(e), e) for e in train_e]
    val = [_blind(read(e), e) for e in val_e]
    warm = max(max(int(getattr(d, "warmup", 1)), 1) for d in dets)

    raw: dict[str, dict[str, Any]] = {}
    for d in dets:
        t0 = time.perf_counter()
        say(f"{d.name}: fit on {len(train)} training recording(s)")
        d.fit(train)
        t_fit = time.perf_counter() - t0
        vs = [_score(d, r, warm) for r in val]
        pool = np.concatenate([v[warm - 1 :] for v in vs])
        thr = float(np.quantile(pool, ALARM_QUANTILE))
        t1 = time.perf_counter()
        per_seed = []
        for bf, bt in blinds:
            sf = np.concatenate([_score(d, r, warm) for r in bf])
            stw = np.concatenate([_score(d, r, warm) for r in bt])
            per_seed.append((sf, stw))
        shift_scores = {
            k: (
                np.concatenate([_score(d, r, warm) for r in bf]),
                np.concatenate([_score(d, r, warm) for r in bt]),
            )
            for k, (_, (bf, bt)) in shift_streams.items()
        }
        t_score = time.perf_counter() - t1
        raw[d.name] = {
            "det": d,
            "threshold": thr,
            "scores": per_seed,
            "shift_scores": shift_scores,
            "seconds": {"fit": round(t_fit, 2), "score": round(t_score, 2)},
            "causal_check": _causal_check(d, blinds[0][0][0]) if d.causal else "not claimed",
        }
        say(f"{d.name}: scored in {t_score:.1f} s")

    rows = []
    zero = {"name": "Constant score", "causal": True, "causal_check": "passed", "constant": True}
    for name, r in [*raw.items(), ("Constant score", None)]:
        ps = []
        for i, (_, st) in enumerate(streams):
            sc = st.scored(warm)
            if r is None:
                f = np.zeros(st.n_steps)
                tw = f
                thr = None
            else:
                f, tw = r["scores"][i]
                thr = r["threshold"]
            ps.append(method_metrics(st, sc, f, tw, threshold=thr))
        row = (
            dict(zero)
            if r is None
            else {
                "name": name,
                "causal": bool(r["det"].causal),
                "causal_check": r["causal_check"],
                "threshold": r["threshold"],
                "seconds": r["seconds"],
            }
        )
        row.update(_aggregate(ps, [st for _, st in streams], seeds))
        rows.append(row)
    rows.sort(key=lambda r: -np.nan_to_num(r["vus_pr"]["mean"], nan=-1.0))
    info = {
        "n_seeds": len(seeds),
        "test_seeds": seeds,
        "scored_from_step": warm,
        "alarm_quantile": ALARM_QUANTILE,
        "threshold_from": f"{len(val)} fault-free validation recording(s)",
        "dataset_info": {
            "suite": ds.info.get("suite", {}).get("name"),
            "faultbed_version": ds.info.get("faultbed_version"),
            "plan_sha256": ds.info.get("plan_sha256"),
        },
    }
    if shifted:
        info["shift"] = _shift_axis(raw, streams, shift_streams, shift_seeds, warm)
    board = Leaderboard(ds.info.get("suite", {}).get("name") or ds.root.name, rows, info)
    if out is not None:
        board.write(out)
    return board


def _shift_axis(
    raw: Mapping[str, Mapping[str, Any]],
    streams: Sequence[tuple[int, Any]],
    shift_streams: Mapping[tuple[str, int], tuple[Any, Any]],
    seeds: Sequence[int],
    warm: int,
) -> dict[str, Any]:
    """Each detector's false alarms on the twins and AUROC against the twin per fault
    kind, per seed and condition, the unshifted missions of each seed as ``reference``
    (:func:`faultbed.detector.evaluation.shift.shift_metrics`), with their summary."""
    from faultbed.detector.evaluation.shift import shift_metrics, summarise_shift

    index = {s: i for i, (s, _) in enumerate(streams)}
    thr = {name: r["threshold"] for name, r in raw.items()}
    conditions = sorted({c for c, _ in shift_streams})
    per_seed = []
    for s in seeds:
        st = streams[index[s]][1]
        row = {"reference": shift_metrics(
            st, st.scored(warm), {n: r["scores"][index[s]] for n, r in raw.items()}, thr
        )}  # fmt: skip
        for c in conditions:
            sst = shift_streams[(c, s)][0]
            scores = {n: r["shift_scores"][(c, s)] for n, r in raw.items()}
            row[c] = shift_metrics(sst, sst.scored(warm), scores, thr)
        per_seed.append(row)
    return {
        "conditions": ["reference", *conditions],
        "seeds": list(seeds),
        "per_seed": per_seed,
        "summary": summarise_shift(per_seed),
    }


def _score(d: Any, rec: Any, warm: int) -> np.ndarray:
    """The detector's score of one recording, checked: (T,), finite past the warm-up."""
    stem = rec.meta["file_stem"]
    s = np.asarray(d.score(rec), dtype=np.float64).reshape(-1)
    if s.shape != (rec.n_samples,):
        raise ValueError(
            f"detector {d.name}: score of {stem} has {s.size} values for {rec.n_samples} steps"
        )
    bad = ~np.isfinite(s[warm - 1 :])
    if bad.any():
        k = int(np.flatnonzero(bad)[0]) + warm - 1
        raise ValueError(
            f"detector {d.name}: score of {stem} is not finite at step {k} "
            f"(only the first warmup - 1 = {warm - 1} steps may be NaN)"
        )
    s[: warm - 1] = 0.0
    return s


def _causal_check(d: Any, rec: Any) -> str:
    """``passed`` if the score of the first half equals the full score's first half."""
    from faultbed.scenarios.recording import Recording

    n = rec.n_samples // 2
    half = Recording(rec.t[:n], rec.data[:n], rec.channels, rec.label[:n], rec.fault[:n], rec.meta)
    a = np.asarray(d.score(half), dtype=np.float64).reshape(-1)
    b = np.asarray(d.score(rec), dtype=np.float64).reshape(-1)[:n]
    if a.shape != b.shape:
        return "failed"
    same = np.isclose(a, b, rtol=1e-6, atol=1e-9) | (np.isnan(a) & np.isnan(b))
    return "passed" if same.all() else "failed"


def _aggregate(
    per_seed: list[dict[str, Any]], streams: list[SeedStream], seeds: list[int]
) -> dict[str, Any]:
    """Means and intervals over seeds, per kind, per mission, above twin."""
    out: dict[str, Any] = {f: figure_ci(f, [m[f] for m in per_seed]) for f in _ROW_FIELDS}
    for f in _ALARM_FIELDS:
        out[f] = figure_ci(f, [m.get("alarms", {}).get(f, float("nan")) for m in per_seed])
    out["above_twin"] = {
        k: v
        for k, v in claim(
            [m["vus_pr"] for m in per_seed], [m["twin_vus_pr"] for m in per_seed]
        ).items()
    }
    kinds: dict[str, list[list[float]]] = {}
    for m, st in zip(per_seed, streams, strict=True):
        a = group_by_kind(st.missions, m["per_mission"])
        b = group_by_kind(st.missions, m["per_mission_twin"])
        for k in a:
            kinds.setdefault(k, [[], []])
            kinds[k][0].append(a[k])
            kinds[k][1].append(b[k])
    out["per_kind"] = {
        k: {
            "vus_pr": figure_ci("vus_pr", a),
            "twin": figure_ci("twin", b),
            "minus_twin": claim(a, b),
        }
        for k, (a, b) in kinds.items()
    }
    missions: dict[str, list[float]] = {}
    for m, st in zip(per_seed, streams, strict=True):
        for sp, v in zip(st.missions, m["per_mission"], strict=True):
            missions.setdefault(sp.name, []).append(v)
    out["per_mission"] = {k: figure_ci("vus_pr", v) for k, v in missions.items()}
    out["per_seed"] = [
        {"seed": s, **{k: m[k] for k in ("vus_pr", "twin_vus_pr", "mission_mean")},
         "alarms": m.get("alarms")}
        for s, m in zip(seeds, per_seed, strict=True)
    ]  # fmt: skip
    return out
