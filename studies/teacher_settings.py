"""Study (not a test): which input scaling the zero-shot TSPulse Teacher should use.

The built-in TSPulse was pretrained on inputs standardised with its corpus's
scaling (48 missions, state of charge 0.6 to 1.0: standard deviation 0.12). A run
used to refit the scaling on its own four training missions, whose charges span a
far narrower band (0.016 in the default run). This compares the two on validation
missions only (the default preset's training and calibration seeds, then its
validation seed 3,000,000 and the two after it, never a test or shift seed):

* per fault kind of the test scenario, the AUROC of the Teacher's scores in the
  fault window against the twin's same steps;
* the share of the twins' steps in alarm, at the run's threshold (the 0.999
  quantile of the calibration mission's scores), per seed and overall;
* the same on seed 3,000,000 with the state of charge at 0.35-0.45 (below every
  training and corpus mission).

Run: ``nice .venv/bin/python studies/tspulse_scaling.py --out studies/results/tspulse_scaling.json``
(about five minutes on 2 cores). The table is in docs/teachers.md, "Input scaling".
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from faultbed.models.teacher import make_teacher
from faultbed.scenarios.schema import load_scenario
from scipy.stats import rankdata

TRAIN_SEEDS = (1_000_000, 1_000_001, 1_000_002, 1_000_003)
CALIBRATION_SEED = 2_000_000
VALIDATION_SEEDS = (3_000_000, 3_000_001, 3_000_002)
LOW_CHARGE = {"battery_soc": [0.35, 0.45]}
ALARM_QUANTILE = 0.999


def auroc(positive: np.ndarray, negative: np.ndarray) -> float:
    """Probability that a positive scores above a negative (ties count half)."""
    r = rankdata(np.concatenate([positive, negative]))
    n_p, n_n = positive.size, negative.size
    return float((r[:n_p].sum() - n_p * (n_p + 1) / 2) / (n_p * n_n))


def pairs(seed: int, conditions: dict | None = None):
    """(kind, faulty, twin) recordings of every mission of the test scenario."""
    scen = load_scenario("paper_test_set")
    if conditions:
        scen = scen.with_conditions(conditions)
    for i, m in enumerate(scen.missions):
        kind = "+".join(sorted({f.kind for f in m.faults}))
        yield kind, scen.simulate(seed, i), scen.twin().simulate(seed, i)


def measure(teachers: dict, seed: int, conditions: dict | None, thresholds: dict) -> dict:
    rows: dict[str, dict] = {name: {"auroc": {}, "alarm": []} for name in teachers}
    for kind, faulty, twin in pairs(seed, conditions):
        lab = faulty.label > 0
        for name, t in teachers.items():
            sf, st = t.score(faulty.data), t.score(twin.data)
            rows[name]["auroc"].setdefault(kind, []).append(auroc(sf[lab], st[lab]))
            rows[name]["alarm"].append(float(np.mean(st >= thresholds[name])))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    nominal = load_scenario("nominal").with_duration(180.0)
    train = [nominal.simulate(s).data for s in TRAIN_SEEDS]
    calib = nominal.simulate(CALIBRATION_SEED)
    channels = calib.channels
    teachers = {
        s: make_teacher("tspulse", channels, weights="builtin", scaling=s).fit(train, seed=0)
        for s in ("fit", "corpus")
    }
    thresholds = {
        s: float(np.quantile(t.score(calib.data), ALARM_QUANTILE)) for s, t in teachers.items()
    }
    out: dict[str, object] = {"thresholds": thresholds, "seeds": {}}
    for seed in VALIDATION_SEEDS:
        out["seeds"][str(seed)] = measure(teachers, seed, None, thresholds)
    out["low_charge"] = measure(teachers, VALIDATION_SEEDS[0], LOW_CHARGE, thresholds)
    for name in teachers:
        per_kind: dict[str, list[float]] = {}
        alarm: list[float] = []
        for row in out["seeds"].values():
            for kind, v in row[name]["auroc"].items():
                per_kind.setdefault(kind, []).extend(v)
            alarm.extend(row[name]["alarm"])
        low = out["low_charge"][name]
        print(
            f"{name:7s} AUROC",
            {k: round(float(np.mean(v)), 3) for k, v in per_kind.items()},
            f"twin alarm share {np.mean(alarm):.3f} (per twin {np.round(alarm, 2).tolist()})",
            "| low charge AUROC",
            {k: round(float(np.mean(v)), 3) for k, v in low["auroc"].items()},
            f"alarm {np.mean(low['alarm']):.3f}",
        )
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
