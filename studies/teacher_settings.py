"""Study (not a test): one Teacher setting compared on validation missions only.

``--kind K --option NAME --values A,B[,C]`` fits the Teacher ``K`` once per value of
``NAME`` (with the ``--fixed`` options), on the default preset's four nominal
training missions (seeds 1,000,000-1,000,003, 180 s), and sets each one's alarm
threshold as a run does: the 0.999 quantile of its scores on the calibration
mission (seed 2,000,000). Then, on the test scenario's missions and their twins at
the validation seeds 3,000,000-3,000,002 (never a test or shift seed), and again at
seed 3,000,000 under each nominal shift of the default preset (``--shifts``):

* per fault kind, the AUROC of the fault window's scores against the twin's same
  steps;
* the share of the twins' steps in alarm.

Runs behind docs/teachers.md (about two to five minutes on 2 cores each)::

    nice .venv/bin/python studies/teacher_settings.py --kind tspulse \\
        --fixed weights=builtin --option scaling --values fit,corpus \\
        --shifts soc_low --out studies/results/tspulse_scaling.json
    nice .venv/bin/python studies/teacher_settings.py --kind residual \\
        --option combine --values max,rms,sumsq --out studies/results/residual_combine.json
"""

from __future__ import annotations

import argparse
import json
import tomllib
from importlib import resources

import numpy as np
from faultbed.models.teacher import make_teacher
from faultbed.scenarios.schema import load_scenario
from scipy.stats import rankdata

TRAIN_SEEDS = (1_000_000, 1_000_001, 1_000_002, 1_000_003)
CALIBRATION_SEED = 2_000_000
VALIDATION_SEEDS = (3_000_000, 3_000_001, 3_000_002)
ALARM_QUANTILE = 0.999


def auroc(positive: np.ndarray, negative: np.ndarray) -> float:
    """Probability that a positive scores above a negative (ties count half)."""
    r = rankdata(np.concatenate([positive, negative]))
    n_p, n_n = positive.size, negative.size
    return float((r[:n_p].sum() - n_p * (n_p + 1) / 2) / (n_p * n_n))


def preset_shifts() -> dict[str, dict]:
    """The default preset's shift conditions (without the unshifted reference)."""
    text = resources.files("faultbed.detector.pipeline").joinpath("presets/default.toml")
    conditions = tomllib.loads(text.read_text())["shift"]["conditions"]
    return {k: v for k, v in conditions.items() if v}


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


def summary(rows: list[dict]) -> dict:
    """Mean AUROC per kind and the mean alarm share over some measured rows."""
    per_kind: dict[str, list[float]] = {}
    alarm: list[float] = []
    for row in rows:
        for kind, v in row["auroc"].items():
            per_kind.setdefault(kind, []).extend(v)
        alarm.extend(row["alarm"])
    return {
        "auroc": {k: round(float(np.mean(v)), 3) for k, v in per_kind.items()},
        "alarm_share": round(float(np.mean(alarm)), 3),
    }


def _value(text: str):
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kind", required=True)
    ap.add_argument("--option", required=True)
    ap.add_argument("--values", required=True, help="comma-separated")
    ap.add_argument("--fixed", action="append", default=[], help="NAME=VALUE, repeatable")
    ap.add_argument("--shifts", default=None, help="comma-separated (default: all)")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    fixed = dict(kv.split("=", 1) for kv in args.fixed)
    fixed = {k: _value(v) for k, v in fixed.items()}
    shifts = preset_shifts()
    if args.shifts is not None:
        shifts = {k: shifts[k] for k in args.shifts.split(",")}
    nominal = load_scenario("nominal").with_duration(180.0)
    train = [nominal.simulate(s).data for s in TRAIN_SEEDS]
    calib = nominal.simulate(CALIBRATION_SEED)
    teachers = {
        v: make_teacher(args.kind, calib.channels, **fixed, **{args.option: _value(v)}).fit(
            train, seed=0
        )
        for v in args.values.split(",")
    }
    thresholds = {
        v: float(np.quantile(t.score(calib.data), ALARM_QUANTILE)) for v, t in teachers.items()
    }
    seeds = {str(s): measure(teachers, s, None, thresholds) for s in VALIDATION_SEEDS}
    shifted = {
        name: measure(teachers, VALIDATION_SEEDS[0], cond, thresholds)
        for name, cond in shifts.items()
    }
    table = {}
    for v in teachers:
        table[v] = {"validation": summary([row[v] for row in seeds.values()])}
        table[v].update({name: summary([row[v]]) for name, row in shifted.items()})
        print(f"{args.option} = {v}:", json.dumps(table[v]))
    if args.out:
        doc = {
            "kind": args.kind,
            "option": args.option,
            "fixed": fixed,
            "shifts": shifts,
            "thresholds": thresholds,
            "summary": table,
            "seeds": seeds,
            "shifted": shifted,
        }
        with open(args.out, "w") as fh:
            json.dump(doc, fh, indent=1)


if __name__ == "__main__":
    main()
