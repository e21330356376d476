"""Study (not a test): the physics-residual Teacher against PCA, per fault kind, with twins.

For each fault kind (power drain, overload, bearing drag, encoder dropout, GNSS
jamming; the library's scenarios, shortened or not with ``--duration``) it simulates
the faulty mission and its fault-free twin at several seeds, fits each Teacher on
nominal missions of *other* seeds, and reports per kind, as mean and standard
deviation over the seeds:

- AUROC: the faulty mission's scores at its faulty steps against every step of the
  twin (1 = every faulty step scores above all of the fault-free run);
- VUS-PR (``faultbed.detector.evaluation.vus.vus_pr``, window 100) of the faulty mission's scores
against
  its labels, and of the twin's scores against the *same* labels (what a Teacher gets
  without seeing the fault: about the labelled fraction for an uninformed score).

Seeds: training missions use the nominal scenario at seeds ``--train-seeds``; the
residual Teacher's settings (``smooth``, ``ratio_smooth``, ``tail``, ``combine``) were
chosen on validation seeds 200-206 (``--validation``), never on the test seeds
300-302 the table reports. The script checks that no simulator seed is shared.

Run: ``nice .venv/bin/python studies/residual_teacher.py [--markdown] [--out r.json]``
(about 2 minutes on one core at the defaults).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from faultbed.detector.evaluation.vus import vus_pr
from faultbed.models.teacher import make_teacher
from faultbed.scenarios.schema import load_scenario
from scipy.stats import rankdata

KINDS = ("power_drain", "overload", "bearing_drag", "encoder_dropout", "gnss_jamming")
VALIDATION_SEEDS = (200, 201, 202, 203, 204, 205, 206)
TEST_SEEDS = (300, 301, 302)


def auroc(positive: np.ndarray, negative: np.ndarray) -> float:
    """Probability that a positive scores above a negative (ties count half)."""
    r = rankdata(np.concatenate([positive, negative]))
    n_p, n_n = positive.size, negative.size
    return float((r[:n_p].sum() - n_p * (n_p + 1) / 2) / (n_p * n_n))


def mission_seeds(name: str, seeds: tuple[int, ...]) -> set[int]:
    """The simulator seeds a scenario uses for scenario seeds ``seeds``."""
    sc = load_scenario(name)
    return {m.seed(s) for s in seeds for m in sc}


def simulate_pairs(duration: float, seeds: tuple[int, ...]) -> dict[str, list[tuple]]:
    """{kind: [(faulty data, twin data, labels), ...]} one per seed."""
    out: dict[str, list[tuple]] = {}
    for kind in KINDS:
        sc = load_scenario(kind).with_duration(duration)
        out[kind] = []
        for s in seeds:
            f = sc.simulate(s)
            t = sc.twin().simulate(s)
            out[kind].append((f.data, t.data, f.label.astype(np.int8)))
    return out


def evaluate(teacher, pairs: dict[str, list[tuple]]) -> tuple[dict, float]:
    """Per kind: lists over seeds of AUROC, VUS-PR faulty and twin; scoring steps/s."""
    res: dict[str, dict[str, list[float]]] = {}
    steps, seconds = 0, 0.0
    for kind, runs in pairs.items():
        r = res[kind] = {"auroc": [], "vus_pr": [], "vus_pr_twin": []}
        for xf, xt, lab in runs:
            t0 = time.perf_counter()
            sf, st = teacher.score(xf), teacher.score(xt)
            seconds += time.perf_counter() - t0
            steps += xf.shape[0] + xt.shape[0]
            r["auroc"].append(auroc(sf[lab == 1], st))
            r["vus_pr"].append(vus_pr(lab, sf, window=100))
            r["vus_pr_twin"].append(vus_pr(lab, st, window=100))
    return res, steps / max(seconds, 1e-9)


def markdown(results: dict, seeds: tuple[int, ...]) -> str:
    """The per-kind table, one row per (kind, Teacher)."""
    lines = [
        f"Mean ± sd over seeds {', '.join(map(str, seeds))}.",
        "",
        "| fault kind | Teacher | AUROC faulty vs twin | VUS-PR faulty | VUS-PR twin |",
        "|---|---|---|---|---|",
    ]
    for kind in KINDS:
        for name, r in results.items():
            m = r["per_kind"][kind]
            cells = [f"{np.mean(m[k]):.3f} ± {np.std(m[k]):.3f}" for k in m]
            lines.append(f"| {kind} | {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=180.0, help="mission length (s)")
    ap.add_argument("--train-seeds", default="100-107", help="nominal training seeds, 'a-b' or a,b")
    ap.add_argument("--validation", action="store_true", help="score seeds 200-206 instead")
    ap.add_argument(
        "--teachers",
        default="residual,pca",
        help="comma list of Teacher kinds; also tspulse-builtin (the shipped pretrained "
        "weights, zero-shot) and tspulse-scratch (fitted as the default preset would)",
    )
    ap.add_argument("--markdown", action="store_true", help="print the table as Markdown")
    ap.add_argument("--out", default=None, help="write the results as JSON here")
    args = ap.parse_args()
    if "-" in args.train_seeds:
        a, b = (int(v) for v in args.train_seeds.split("-"))
        train_seeds = tuple(range(a, b + 1))
    else:
        train_seeds = tuple(int(v) for v in args.train_seeds.split(","))
    seeds = VALIDATION_SEEDS if args.validation else TEST_SEEDS
    used = mission_seeds("nominal", train_seeds)
    for kind in KINDS:
        clash = used & mission_seeds(kind, seeds)
        if clash:
            raise SystemExit(f"seeds {sorted(clash)} are both training and evaluation seeds")

    t0 = time.perf_counter()
    nominal = load_scenario("nominal").with_duration(args.duration)
    recs = [nominal.simulate(s) for s in train_seeds]
    train = [r.data for r in recs]
    channels = list(recs[0].channels)
    pairs = simulate_pairs(args.duration, seeds)
    sim_s = time.perf_counter() - t0
    print(
        f"simulated {len(train)} training missions and {2 * len(KINDS) * len(seeds)} "
        f"faulty/twin missions in {sim_s:.0f} s",
        flush=True,
    )

    results = {}
    # Named variants of a kind: the options each is built with.
    variants = {
        "tspulse-builtin": ("tspulse", {"weights": "builtin", "threads": 1}),
        "tspulse-scratch": ("tspulse", {"max_steps": 40, "threads": 1}),
    }
    for kind in args.teachers.split(","):
        base, opts = variants.get(kind, (kind, {}))
        teacher = make_teacher(base, channels, **opts)
        t1 = time.perf_counter()
        teacher.fit(train, seed=0, time_budget_s=60.0)
        fit_s = time.perf_counter() - t1
        per_kind, steps_per_s = evaluate(teacher, pairs)
        results[kind] = {
            "fit_seconds": fit_s,
            "scoring_steps_per_s": steps_per_s,
            "channels_read": len(getattr(teacher, "inner", teacher).channels),
            "per_kind": per_kind,
        }
        print(f"{kind}: fit {fit_s:.1f} s, scoring {steps_per_s:,.0f} steps/s", flush=True)
        for k, m in per_kind.items():
            print(
                f"  {k:16s} AUROC {np.mean(m['auroc']):.3f} ± {np.std(m['auroc']):.3f}  "
                f"VUS-PR {np.mean(m['vus_pr']):.3f} ± {np.std(m['vus_pr']):.3f}  "
                f"twin {np.mean(m['vus_pr_twin']):.3f} ± {np.std(m['vus_pr_twin']):.3f}",
                flush=True,
            )
    if args.markdown:
        print(markdown(results, seeds))
    if args.out:
        meta = {
            "duration_s": args.duration,
            "train_seeds": list(train_seeds),
            "seeds": list(seeds),
            "results": results,
        }
        with open(args.out, "w") as f:
            json.dump(meta, f, indent=1, default=float)


if __name__ == "__main__":
    main()
