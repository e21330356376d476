"""Study (not a test): where does the static Student lose the residual Teacher's ranking?

The default preset reports the static Student's Spearman rank correlation with its
Teacher on the held-out, unaugmented validation windows (0.33 with both
augmentations, 0.04-0.17 with the statistical copies alone). This script rebuilds a
setting like the default preset's and measures, each with a number, the candidate
causes (docs/teachers.md, "Does the Student keep the Teacher's ranking?"):

(a) which windows the all-window Spearman is made of: Spearman on the fault steps
    only, on the nominal steps of the faulty missions, on the fault-free twins, and
    AUROC of the Student's score for the Teacher's top-decile steps against the rest;
(b) the pseudo-labels: Spearman of the Teacher's raw scores with the pseudo-labels
    (log compression and z-score are monotone; only the trailing rolling mean over
    L/2 steps can reorder), and the Student against the *smoothed* Teacher;
(c) fit and capacity: Spearman with the pseudo-labels on the training windows, on
    the fit's own held-out tail, and on validation, for the ridge penalty chosen and
    100x either side, without level features, for other n_kernels and L, for caps
    on the weights gamma of e^0 (unweighted), e^1, e^2 (default e^3), and for other
    targets (no log compression; the Teacher's empirical distribution);
(d) train/validation shift: the same Student distilled with one more validation
    seed's missions (faults of the kinds under test) in its corpus, scored on the
    other validation seed; and a linear probe fitted on the validation seed itself
    (an in-sample ceiling of the feature space).

Setting: the default preset's four nominal training missions of 180 s (training
seeds 1,000,000-1,000,003), the residual Teacher fitted on them, six simulated
physical copies per mission (fault kinds other than the test set's) and six
statistical copies (n_aug), the Student of the default preset (k = 2,000, L = 100);
held-out missions: the ``paper_test_set`` scenario at validation seeds 3,000,000 to
3,000,002 (the [validation] range of detector/pipeline/presets/default.toml, whose one
seed is 3,000,000; the script refuses any seed of the test range, which starts at
4,000,000) with their fault-free twins. (d) uses the first two of them.

Run (from the repository root; about 11 minutes on one busy core, 1.5 of them
simulating; the simulations are cached under ``runs/study-distill/``)::

    OPENBLAS_NUM_THREADS=1 NUMBA_NUM_THREADS=1 nice python studies/distill_ranking.py \
        --out studies/results/distill_ranking.json

``--quick`` runs only the Students of (a), (b) and (d); ``--only NAME ...`` the
Students named (e.g. ``--only "physical max_weight=e^0"``).
Everything is seeded (run seed 0, as the preset); the same arguments give the same
numbers.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
from faultbed.detector.evaluation.vus import find_window, vus_pr
from faultbed.models.distill import distill, pseudo_targets, ranking_agreement
from faultbed.models.student import StudentConfig
from faultbed.models.teacher import make_teacher
from scipy.stats import rankdata, spearmanr

TRAIN_SEEDS = (1_000_000, 1_000_001, 1_000_002, 1_000_003)
VALIDATION_SEEDS = (3_000_000, 3_000_001, 3_000_002)
TEST_SEED_START = 4_000_000  # detector/pipeline/config.py: first test seed; never used here
DURATION_S = 180.0
N_AUG = 6
N_PHYSICAL = 6
RUN_SEED = 0


# ----------------------------------------------------------------------------- data
def simulate_all(cache: Path) -> dict[str, Any]:
    """Training missions, their physical copies, validation missions and twins."""
    from faultbed.scenarios.augment import physical_copies
    from faultbed.scenarios.schema import load_scenario

    if any(s >= TEST_SEED_START for s in VALIDATION_SEEDS + TRAIN_SEEDS):
        raise SystemExit("refusing a seed of the test range")
    f = cache / f"data-{len(VALIDATION_SEEDS)}.npz"
    if f.is_file():
        with np.load(f, allow_pickle=False) as z:
            d = {k: z[k] for k in z.files}
        out: dict[str, Any] = {"channels": tuple(d.pop("channels").tolist())}
        for k in ("train", "physical"):
            out[k] = [d[f"{k}/{i}"] for i in range(int(d[f"n/{k}"]))]
        for s in VALIDATION_SEEDS:
            n = int(d[f"n/val{s}"])
            out[f"val{s}"] = [
                (d[f"val{s}/f{i}"], d[f"val{s}/t{i}"], d[f"val{s}/l{i}"], str(d[f"val{s}/k{i}"]))
                for i in range(n)
            ]
        return out
    scen = load_scenario("nominal").with_duration(DURATION_S)
    test = load_scenario("paper_test_set")
    exclude = sorted({ft.kind for m in test.missions for ft in m.faults})
    arrays: dict[str, np.ndarray] = {}
    train = []
    for s in TRAIN_SEEDS:
        r = scen.simulate(s)
        train.append(r.data)
        channels = tuple(r.channels)
    physical = []
    for i, s in enumerate(TRAIN_SEEDS):
        # The same fault draw as the pipeline's physical_missions (run seed 0).
        draw = int(np.random.SeedSequence([RUN_SEED, 7, i]).generate_state(1)[0])
        physical += [
            r.data for r in physical_copies(scen, s, N_PHYSICAL, seed=draw, exclude_kinds=exclude)
        ]
    for k, xs in (("train", train), ("physical", physical)):
        arrays[f"n/{k}"] = np.array(len(xs))
        for i, x in enumerate(xs):
            arrays[f"{k}/{i}"] = x
    twin = test.twin()
    for s in VALIDATION_SEEDS:
        arrays[f"n/val{s}"] = np.array(len(test.missions))
        for i, m in enumerate(test.missions):
            rf = test.simulate(s, i)
            rt = twin.simulate(s, i)
            arrays[f"val{s}/f{i}"] = rf.data
            arrays[f"val{s}/t{i}"] = rt.data
            arrays[f"val{s}/l{i}"] = rf.label.astype(np.int8)
            arrays[f"val{s}/k{i}"] = np.array("+".join(sorted({ft.kind for ft in m.faults})))
    arrays["channels"] = np.array(channels)
    cache.mkdir(parents=True, exist_ok=True)
    np.savez(f, **arrays)
    return simulate_all(cache)


# ----------------------------------------------------------------------------- measures
def spearman(a: np.ndarray, b: np.ndarray) -> float:
    """Spearman rank correlation; NaN for fewer than 3 points or a constant input."""
    ok = np.isfinite(a) & np.isfinite(b)
    a, b = a[ok], b[ok]
    if a.size < 3 or np.std(a) == 0 or np.std(b) == 0:
        return float("nan")
    return float(spearmanr(a, b).statistic)


def auroc(score: np.ndarray, positive: np.ndarray) -> float:
    """P(score of a positive > score of a negative), ties half."""
    pos = np.asarray(positive, bool)
    n_p, n_n = int(pos.sum()), int((~pos).sum())
    if n_p == 0 or n_n == 0:
        return float("nan")
    r = rankdata(score)
    return float((r[pos].sum() - n_p * (n_p + 1) / 2) / (n_p * n_n))


def trailing_mean(s: np.ndarray, n: int) -> np.ndarray:
    """The pseudo-labels' trailing rolling mean (faultbed.models.pseudolabels)."""
    from faultbed.models.pseudolabels import smooth_scores

    return smooth_scores(s, n)


class Memo:
    """Teacher scores memoised by array identity bytes (the residual Teacher is cheap,
    but a study distils a dozen Students from one corpus)."""

    def __init__(self, teacher: Any) -> None:
        self.t = teacher
        self.channels = teacher.channels
        self.min_length = getattr(teacher, "min_length", 1)
        self._m: dict[tuple, np.ndarray] = {}

    def score(self, x: np.ndarray) -> np.ndarray:
        k = (x.shape, hash(x.tobytes()))
        if k not in self._m:
            self._m[k] = np.asarray(self.t.score(x), dtype=np.float64)
        return self._m[k]


class Ecdf(Memo):
    """The Teacher's score through the empirical CDF of its scores on the nominal
    training missions (monotone: the same ranking, bounded targets)."""

    def __init__(self, memo: Memo, train: list[np.ndarray]) -> None:
        super().__init__(memo)
        self._ref = np.sort(np.concatenate([memo.score(x) for x in train]))

    def score(self, x: np.ndarray) -> np.ndarray:
        s = self.t.score(x)
        return np.searchsorted(self._ref, s, side="right") / self._ref.size


def static(student: Any, x: np.ndarray) -> np.ndarray:
    """Offline head score x'w on every step (NaN in the warm-up), as the pipeline's."""
    f = student.stream_features(x)
    out = np.full(f.shape[0], np.nan)
    ok = np.isfinite(f).all(axis=1)
    out[ok] = f[ok].astype(np.float64) @ np.asarray(student.head.w, dtype=np.float64)
    return out


def validation_measures(student: Any, memo: Memo, val: list, smooth: int) -> dict[str, float]:
    """(a) and (b) on one validation seed's missions and twins."""
    s_f, t_f, lab, s_t, t_t, kind_of = [], [], [], [], [], []
    for xf, xt, lb, kind in val:
        s_f.append(static(student, xf))
        t_f.append(memo.score(xf))
        s_t.append(static(student, xt))
        t_t.append(memo.score(xt))
        lab.append(lb)
        kind_of.append(np.full(lb.size, kind))
    ts_f = np.concatenate([trailing_mean(t, smooth) for t in t_f])
    sf, tf, lb, st, tt = map(np.concatenate, (s_f, t_f, lab, s_t, t_t))
    kinds = np.concatenate(kind_of)
    sc = np.isfinite(sf)  # the pipeline's scored steps: past each mission's warm-up
    # the pipeline's VUS-PR window: from the first three missions' data
    win = int(find_window(np.concatenate([v[0] for v in val[:3]])))
    f = sc & (lb == 1)
    # (a): all, fault-only, nominal-only Spearman, the top-decile AUROC and the
    # nominal-blind reference, as the pipeline's report computes them
    agree = ranking_agreement(sf[sc], tf[sc], lb[sc], top=0.1)
    r = {
        "spearman_all": agree["all"],
        "spearman_fault": agree["fault"],
        "spearman_nominal": agree["nominal"],
        "spearman_twins": spearman(st, tt),
        "spearman_all_vs_smoothed_teacher": spearman(sf[sc], ts_f[sc]),
        "spearman_fault_vs_smoothed_teacher": spearman(sf[f], ts_f[f]),
        "auroc_teacher_top_decile": agree["top_auroc"],
        "auroc_fault_student": auroc(sf[sc], lb[sc] == 1),
        "auroc_fault_teacher": auroc(tf[sc], lb[sc] == 1),
        "auroc_fault_smoothed_teacher": auroc(ts_f[sc], lb[sc] == 1),
        # (b) on held-out data: how much of the raw ranking survives the smoothing
        "teacher_raw_vs_smoothed": spearman(tf[sc], ts_f[sc]),
        "vus_pr_student": float(vus_pr(lb[sc], sf[sc], win)),
        "vus_pr_teacher": float(vus_pr(lb[sc], tf[sc], win)),
        "fault_fraction": float(lb[sc].mean()),
        # (a) reference: a score equal to the Teacher's on the fault steps and carrying
        # none of its ranking among the nominal ones (its nominal values shuffled)
        "reference_nominal_shuffled": agree["nominal_blind"],
    }
    for k in sorted(set(kinds.tolist())):
        m = sc & (kinds == k)
        r[f"spearman_mission_{k}"] = spearman(sf[m], tf[m])
    return r


def training_measures(
    student: Any, memo: Memo, corpus: dict[str, list], smooth: int, rep: Any
) -> dict[str, float]:
    """(b) and (c) on the training corpus: raw Teacher vs pseudo-labels, Student vs
    pseudo-labels in sample (final ridge) per part of the corpus, and the fit's own
    held-out tail (fit_info)."""
    allx = [x for xs in corpus.values() for x in xs]
    scores = [memo.score(x) for x in allx]
    pairs = pseudo_targets(
        scores, smooth, score_transform=rep.score_transform, max_weight=rep.max_weight
    )
    raw = np.concatenate(scores)
    y = np.concatenate([p[0] for p in pairs])
    out = {
        "teacher_raw_vs_pseudolabel_train": spearman(raw, y),
        "heldout_tail_spearman": rep.heldout_spearman,
        "alpha": float(student.config.alpha),
    }
    i = 0
    for part, xs in corpus.items():
        ss, yy = [], []
        for x in xs:
            ss.append(static(student, x))
            yy.append(pairs[i][0])
            i += 1
        out[f"train_insample_{part}"] = spearman(np.concatenate(ss), np.concatenate(yy))
    return out


# ----------------------------------------------------------------------------- study
def run(args: argparse.Namespace) -> dict[str, Any]:
    t0 = time.perf_counter()
    data = simulate_all(Path(args.cache))
    print(f"data ready in {time.perf_counter() - t0:.0f} s", flush=True)
    teacher = make_teacher("residual", data["channels"]).fit(
        data["train"], seed=RUN_SEED, time_budget_s=300.0
    )
    memo = Memo(teacher)
    va, vb = (data[f"val{s}"] for s in VALIDATION_SEEDS[:2])
    base = StudentConfig(window=100, n_kernels=2000, lam=0.99)
    res: dict[str, Any] = {
        "setting": {
            "train_seeds": TRAIN_SEEDS,
            "validation_seeds": VALIDATION_SEEDS,
            "duration_s": DURATION_S,
            "n_aug": N_AUG,
            "n_physical": N_PHYSICAL,
            "run_seed": RUN_SEED,
        },
        "students": {},
    }

    def one(
        name: str,
        cfg: StudentConfig,
        n_aug: int,
        extra: list,
        evals: dict[str, list],
        train_m: bool = True,
        teacher: Any = None,
        **opts: Any,
    ) -> None:
        if args.only and name not in args.only:
            return
        t = time.perf_counter()
        st, rep = distill(
            data["train"],
            teacher or memo,
            n_aug=n_aug,
            config=cfg,
            seed=RUN_SEED,
            extra=extra,
            **opts,
        )
        smooth = rep.smooth
        row: dict[str, Any] = {
            "config": {
                "window": cfg.window,
                "n_kernels": cfg.n_kernels,
                "alpha": cfg.alpha,
                "level_features": cfg.level_features,
                "n_aug": n_aug,
                "n_extra": len(extra),
                **opts,
            }
        }
        for vname, v in evals.items():
            row[vname] = validation_measures(st, memo, v, smooth)
        if train_m:
            # The statistical copies are regenerated inside distill; in-sample measures
            # are taken on the originals and the physical copies (what is re-creatable).
            corpus = {"originals": data["train"]}
            if extra:
                corpus["extra"] = extra
            row["train"] = training_measures(st, teacher or memo, corpus, smooth, rep)
        row["seconds"] = round(time.perf_counter() - t, 1)
        res["students"][name] = row
        first = row[next(iter(evals))]
        print(
            f"{name}: validation Spearman all {first['spearman_all']:.3f}, "
            f"fault {first['spearman_fault']:.3f} ({row['seconds']} s)",
            flush=True,
        )

    ev = {f"val{s}": data[f"val{s}"] for s in VALIDATION_SEEDS}
    phys = data["physical"]
    one("both", base, N_AUG, phys, ev)
    one("statistical", base, N_AUG, [], ev)
    one("physical", base, 0, phys, ev)
    # (d) shift: the other validation seed's missions and twins join the corpus.
    vb_x = [x for xf, xt, _, _ in vb for x in (xf, xt)]
    va_x = [x for xf, xt, _, _ in va for x in (xf, xt)]
    one("both+val_b", base, N_AUG, phys + vb_x, {f"val{VALIDATION_SEEDS[0]}": va}, train_m=False)
    one("both+val_a", base, N_AUG, phys + va_x, {f"val{VALIDATION_SEEDS[1]}": vb}, train_m=False)
    # in-sample ceiling: fitted on validation seed a itself, scored on it
    one("ceiling_val_a", base, 0, va_x, {f"val{VALIDATION_SEEDS[0]}": va}, train_m=False)
    if not args.quick:
        alpha = res["students"].get("both", {}).get("train", {}).get("alpha", 2360.8286)
        for lab, a in (("alpha/100", alpha / 100), ("alpha*100", alpha * 100)):
            one(f"both {lab}", dataclasses.replace(base, alpha=a), N_AUG, phys, ev)
        one("both no-level", dataclasses.replace(base, level_features=False), N_AUG, phys, ev)
        one("both k=500", dataclasses.replace(base, n_kernels=500), N_AUG, phys, ev)
        one("both L=50", dataclasses.replace(base, window=50), N_AUG, phys, ev)
        one("both L=200", dataclasses.replace(base, window=200), N_AUG, phys, ev)
        # targets: the ridge fits weighted squared error, not a ranking
        # gamma's cap: 1 = unweighted ridge, e^3 = the default
        for k in (0, 1, 2):
            one(f"both max_weight=e^{k}", base, N_AUG, phys, ev, max_weight=math.exp(k))
        one("physical max_weight=e^0", base, 0, phys, ev, max_weight=1.0)
        one("statistical max_weight=e^0", base, N_AUG, [], ev, max_weight=1.0)
        # the shorter window ranked fault windows better at e^3: with e^0 too?
        short = dataclasses.replace(base, window=50)
        one("physical max_weight=e^0 L=50", short, 0, phys, ev, max_weight=1.0)
        one("both transform=none", base, N_AUG, phys, ev, score_transform="none")
        ecdf = Ecdf(memo, data["train"])
        one("both ecdf-target", base, N_AUG, phys, ev, teacher=ecdf, score_transform="none")
    res["seconds"] = round(time.perf_counter() - t0, 1)
    return res


def _finite(v: Any) -> Any:
    """NaN -> None (strict JSON), recursively."""
    if isinstance(v, dict):
        return {k: _finite(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_finite(x) for x in v]
    if isinstance(v, float) and math.isnan(v):
        return None
    return v


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--cache", default="runs/study-distill")
    p.add_argument("--out", default=None, help="write the numbers as JSON here")
    p.add_argument("--quick", action="store_true")
    p.add_argument("--only", nargs="*", default=None, help="run only these Students")
    args = p.parse_args()
    res = run(args)
    text = json.dumps(_finite(res), indent=1)
    if args.out:
        Path(args.out).write_text(text)
    print(text)


if __name__ == "__main__":
    main()
