"""Study (not a test): does the pretrained TSPulse see faults zero-shot?

Simulates short fault missions of five kinds (``power_drain``, ``overload``,
``bearing_drag``, ``encoder_dropout``, ``gnss_jamming`` from ``scenarios/library``)
and their fault-free twins, fits each Teacher on nominal missions, and prints, per
fault kind, the faulty-vs-twin AUROC (scores at the fault window's steps of the
faulty mission against the same steps of its twin) and VUS-PR (``faultbed.detector.evaluation.vus``,
window 100) of the faulty mission beside its twin's (the twin scored against the
faulty mission's labels).

Teachers: ``pretrained`` (the weights shipped with faultbed, used zero-shot: only
scaling and calibration are fitted), ``pretrained-alt`` (the same corpus pretrained
with the other RevIN setting, from ``--alt-weights``), ``scratch`` (the default
preset's TSPulse options: trained from scratch for 40 steps), ``scratch-revin``
(the same with RevIN on), ``pca``.

Seeds: these are *validation-style* missions. Nominal fitting missions use seeds
6,000,000 + i, fault missions 7,000,000 + k; both are disjoint from the pretraining
corpus (9,000,000 + i) and from every split of a run config (1e6 .. 5e6), so choices
made here (the RevIN setting) never see the paper test set or the test seeds.

Run: ``nice python studies/tspulse_pretrained.py --out study.json [--teachers ...]``;
``--merge A.json B.json`` prints the table of several partial runs.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from faultbed.detector.evaluation.vus import vus_pr
from faultbed.models.teacher import make_teacher

FAULTS = ("power_drain", "overload", "bearing_drag", "encoder_dropout", "gnss_jamming")
FIT_SEED = 6_000_000
FAULT_SEED = 7_000_000
WINDOW = 100
#: torch threads: on a shared 2-core machine, 2 spinning threads are ~10x slower than 1.
THREADS = 1


def auroc(pos: np.ndarray, neg: np.ndarray) -> float:
    """Probability that a positive outscores a negative (ties count half)."""
    from scipy.stats import rankdata

    r = rankdata(np.r_[pos, neg])
    n1, n0 = len(pos), len(neg)
    return float((r[:n1].sum() - n1 * (n1 + 1) / 2) / (n1 * n0))


def simulate(n_fit: int, fit_s: float, n_seeds: int, fault_s: float) -> dict:
    """Nominal fitting missions and (faulty, twin) pairs per fault kind."""
    from faultbed.scenarios.schema import load_scenario

    nominal = load_scenario("nominal").with_duration(fit_s)
    fit = [nominal.simulate(FIT_SEED + i) for i in range(n_fit)]
    pairs = {}
    for kind in FAULTS:
        scen = load_scenario(kind).with_duration(fault_s)
        pairs[kind] = [
            (scen.simulate(FAULT_SEED + k), scen.twin().simulate(FAULT_SEED + k))
            for k in range(n_seeds)
        ]
    return {"fit": fit, "pairs": pairs, "channels": tuple(fit[0].channels)}


def teacher_for(name: str, channels: tuple[str, ...], alt: Path | None, mask_groups: int):
    if name == "pretrained":
        return make_teacher(
            "tspulse",
            channels,
            weights="builtin",
            device="cpu",
            mask_groups=mask_groups,
            threads=THREADS,
        )
    if name == "pretrained-alt":
        if alt is None:
            raise ValueError("pretrained-alt needs --alt-weights")
        return make_teacher(
            "tspulse", channels, weights=alt, device="cpu", mask_groups=mask_groups, threads=THREADS
        )
    if name == "scratch":
        # detector/pipeline/presets/default.toml [teacher.tspulse] and time_budget_s
        return make_teacher("tspulse", channels, max_steps=40, device="cpu", threads=THREADS)
    if name == "scratch-revin":
        return make_teacher(
            "tspulse", channels, max_steps=40, device="cpu", revin=True, threads=THREADS
        )
    if name == "pca":
        return make_teacher("pca", channels)
    raise ValueError(f"unknown Teacher {name!r}")


def evaluate(name: str, data: dict, alt: Path | None, mask_groups: int) -> dict:
    channels = data["channels"]
    t = teacher_for(name, channels, alt, mask_groups)
    t0 = time.perf_counter()
    t.fit([r.data for r in data["fit"]], seed=0, time_budget_s=300.0)
    fit_s = time.perf_counter() - t0
    rows = {}
    steps, score_s = 0, 0.0
    for kind, pairs in data["pairs"].items():
        per = []
        for faulty, twin in pairs:
            ts = time.perf_counter()
            sf, st = t.score(faulty.data), t.score(twin.data)
            score_s += time.perf_counter() - ts
            steps += faulty.data.shape[0] + twin.data.shape[0]
            lab = faulty.label.astype(bool)
            per.append(
                {
                    "auroc": auroc(sf[lab], st[lab]),
                    "vus_pr": vus_pr(lab, sf, window=WINDOW),
                    "twin_vus_pr": vus_pr(lab, st, window=WINDOW),
                }
            )
        rows[kind] = {k: float(np.mean([p[k] for p in per])) for k in per[0]}
        rows[kind]["per_seed"] = per
    res = {
        "teacher": name,
        "fit_s": fit_s,
        "score_steps_per_s": steps / score_s,
        "faults": rows,
    }
    if name.startswith("scratch"):
        res["revin"] = t.settings["revin"]
        res["mask_groups"] = t.mask_groups
    if getattr(t, "pretrained", None) is not None:
        res["revin"] = t.settings["revin"]
        res["mask_groups"] = mask_groups
    return res


def throughput(
    data: dict, mask_groups: int, threads: int, n_steps: int, seed: int, name: str = "pretrained"
) -> dict:
    """Steps/s of a Teacher scoring one nominal mission of ``n_steps`` steps."""
    from faultbed.scenarios.schema import load_scenario

    rec = load_scenario("nominal").with_duration(n_steps / 50.0).simulate(seed)
    t = teacher_for(name, data["channels"], None, mask_groups)
    inner = getattr(t, "inner", t)  # make_teacher wraps it to drop duplicate channels
    inner.threads = threads
    t.fit([r.data for r in data["fit"]], seed=0)
    inner.cache = False  # measure the model, not the cache
    inner._cache.clear()
    t0 = time.perf_counter()
    t.score(rec.data)
    dt = time.perf_counter() - t0
    return {
        "teacher": name,
        "mask_groups": mask_groups,
        "threads": threads,
        "steps": n_steps,
        "seconds": dt,
        "steps_per_s": n_steps / dt,
    }


def table(results: list[dict]) -> str:
    lines = [
        "| fault kind | Teacher | AUROC vs twin | VUS-PR | twin VUS-PR |",
        "|---|---|---|---|---|",
    ]
    for kind in FAULTS:
        for r in results:
            if kind in r.get("faults", {}):
                f = r["faults"][kind]
                label = r["teacher"] + (
                    f" (RevIN {'on' if r['revin'] else 'off'}, g={r['mask_groups']})"
                    if "revin" in r
                    else ""
                )
                lines.append(
                    f"| {kind} | {label} | {f['auroc']:.2f} | {f['vus_pr']:.2f} | "
                    f"{f['twin_vus_pr']:.2f} |"
                )
    lines.append("")
    lines.append("| Teacher | mean AUROC | mean VUS-PR | mean twin VUS-PR | scoring steps/s |")
    lines.append("|---|---|---|---|---|")
    for r in results:
        if "faults" not in r:
            continue
        fs = r["faults"].values()
        label = r["teacher"] + (
            f" (RevIN {'on' if r['revin'] else 'off'}, g={r['mask_groups']})"
            if "revin" in r
            else ""
        )
        lines.append(
            f"| {label} | {np.mean([f['auroc'] for f in fs]):.2f} | "
            f"{np.mean([f['vus_pr'] for f in fs]):.2f} | "
            f"{np.mean([f['twin_vus_pr'] for f in fs]):.2f} | {r['score_steps_per_s']:.0f} |"
        )
    for r in results:
        for th in r.get("throughput", []):
            lines.append(
                f"\nthroughput ({th['teacher']}, mask_groups {th['mask_groups']}, "
                f"{th['threads']} thread(s)): "
                f"{th['steps_per_s']:.0f} steps/s on a {th['steps']}-step mission"
            )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--teachers", default="pretrained,pretrained-alt,scratch,pca")
    ap.add_argument("--alt-weights", type=Path, default=None)
    ap.add_argument("--mask-groups", default="4", help="comma list, for the pretrained ones")
    ap.add_argument("--fit-missions", type=int, default=4)
    ap.add_argument("--fit-s", type=float, default=180.0)
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--fault-s", type=float, default=90.0)
    ap.add_argument("--throughput", action="store_true", help="also time a 9000-step mission")
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--merge", nargs="+", type=Path, default=None)
    a = ap.parse_args(argv)
    if a.merge:
        results = [r for p in a.merge for r in json.loads(p.read_text())["results"]]
        print(table(results))
        return
    data = simulate(a.fit_missions, a.fit_s, a.seeds, a.fault_s)
    results = []
    groups = [int(g) for g in a.mask_groups.split(",")]
    for name in a.teachers.split(","):
        for g in groups if name.startswith("pretrained") else [4]:
            print(f"{name} (mask_groups {g}) ...", file=sys.stderr, flush=True)
            results.append(evaluate(name, data, a.alt_weights, g))
    if a.throughput:
        results.append(
            {
                "teacher": "throughput",
                "throughput": [
                    throughput(data, g, th, 9000, FIT_SEED + 100) for g in groups for th in (1, 2)
                ],
            }
        )
    doc = {
        "settings": {**{k: str(v) for k, v in vars(a).items()}, "fit_seed": FIT_SEED},
        "fault_seed": FAULT_SEED,
        "results": results,
    }
    if a.out:
        a.out.write_text(json.dumps(doc, indent=1))
    print(table(results))


if __name__ == "__main__":
    main()
