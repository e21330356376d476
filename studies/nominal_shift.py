"""Study (not a test): the residual Teacher outside its training conditions.

It is fitted on three nominal 2-minute missions whose charges lie in [0.64, 0.78]
at 20 C ambient (the new-user report's setting). Each fault kind's library
scenario is then simulated at another seed with its fault-free twin, its nominal
conditions shifted one at a time: the battery's state of charge below and above
the training band, the ambient temperature, the payload. Per shift and fault kind
it reports the AUROC of the fault window's scores against the twin's same steps,
and, per shift, the twin's median score and the residual that sets it (the score is
the maximum over the residuals).

Run: ``nice .venv/bin/python studies/nominal_shift.py [--out r.json]`` (about two
minutes on one core). The table is in docs/teachers.md, "Under nominal shift".
"""

from __future__ import annotations

import argparse
import dataclasses
import json

import numpy as np
from faultbed.models.teacher import make_teacher
from faultbed.scenarios.mission import simulate
from faultbed.scenarios.schema import load_scenario
from scipy.stats import rankdata

KINDS = ("overload", "bearing_drag", "power_drain", "encoder_dropout", "gnss_jamming")
TRAIN_SOC = (0.648, 0.685, 0.78)
TRAIN_SEED, TEST_SEED = 4100, 77
SHIFTS = {
    "in range (soc 0.70)": {"battery_soc": [0.70, 0.70]},
    "soc 0.627": {"battery_soc": [0.627, 0.627]},
    "soc 0.55": {"battery_soc": [0.55, 0.55]},
    "soc 0.95": {"battery_soc": [0.95, 0.95]},
    "ambient 5 C": {"ambient_temp_c": 5.0},
    "ambient 35 C": {"ambient_temp_c": 35.0},
    "payload 0 kg": {"payload_kg": [0.0, 0.0]},
    "payload 38 kg": {"payload_kg": [38.0, 38.0]},
}


def auroc(positive: np.ndarray, negative: np.ndarray) -> float:
    """Probability that a positive scores above a negative (ties count half)."""
    r = rankdata(np.concatenate([positive, negative]))
    n_p, n_n = positive.size, negative.size
    return float((r[:n_p].sum() - n_p * (n_p + 1) / 2) / (n_p * n_n))


def mission(name: str, seed: int, duration: float, *, twin: bool = False, **changes):
    sc = load_scenario(name).with_duration(duration)
    sc = sc.twin() if twin else sc
    m = sc.get()
    spec = dataclasses.replace(m.spec, **changes)
    return simulate(spec, m.seed(seed), m.faults, scenario=sc.metadata(m))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    train = [
        mission("nominal", TRAIN_SEED + i, args.duration, battery_soc=[s, s])
        for i, s in enumerate(TRAIN_SOC)
    ]
    teacher = make_teacher("residual", train[0].channels).fit([r.data for r in train], seed=0)
    inner, keep = teacher.inner, teacher._keep
    rows = {}
    for label, change in SHIFTS.items():
        row: dict[str, object] = {}
        for kind in KINDS:
            f = mission(kind, TEST_SEED, args.duration, **change)
            tw = mission(kind, TEST_SEED, args.duration, twin=True, **change)
            lab = f.label > 0
            row[kind] = auroc(teacher.score(f.data)[lab], teacher.score(tw.data)[lab])
        with np.errstate(all="ignore"):
            med = np.nanmedian(np.abs(inner.residuals(tw.data[:, keep])), axis=0)
        top = int(np.nanargmax(med))
        row["twin_median_score"] = float(np.median(teacher.score(tw.data)))
        row["top_residual"] = [inner.residual_names[top], float(med[top])]
        rows[label] = row
        print(label, {k: round(v, 2) if isinstance(v, float) else v for k, v in row.items()})
    if args.out:
        with open(args.out, "w") as fh:
            json.dump({"train_soc": TRAIN_SOC, "duration_s": args.duration, "rows": rows}, fh,
                      indent=1)  # fmt: skip


if __name__ == "__main__":
    main()
