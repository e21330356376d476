"""Distillation: augment -> Teacher scores -> pseudo-labels -> Student.

docs/method.md, steps 2-5, on numpy arrays:

1. each training series gets ``n_aug`` augmented copies (:func:`faultbed.models.augment.augment`,
   copy seeds from ``SeedSequence(seed)``);
2. the Teacher scores every step of the originals and the copies;
3. pseudo-labels over the whole corpus with one global scale
   (:func:`faultbed.models.pseudolabels.pseudo_labels_many`): trailing rolling mean over
   ``smooth`` steps (default half the Student's window), z-score, gamma;
   two documented choices the paper leaves open come first and last:

   - ``score_transform="log"`` (default): the Teacher's scores are first compressed,
     ``s' = log1p((s - min s) / (median s - min s))`` over the corpus (monotone, so
     rankings are the Teacher's; nominal steps sit near log 2). Calibrated
     reconstruction errors are heavy-tailed: on simulated missions the PCA Teacher's
     median is 0.6 and its maximum 146,000, so the z-score squeezes every nominal
     step onto one value and gamma reaches 7e11: the ridge then fits a handful of
     windows (held-out Pearson 0.00). ``"none"`` keeps the scores as they are;
   - ``max_weight`` (default e^3, about 20): gamma is capped there, which keeps the
     paper's exponential emphasis over the usual z range (0 to 3) without letting a
     few windows outweigh all others. None applies the paper's weights as they are;
4. the Student is fitted on originals + copies with targets y and weights gamma
   (:meth:`faultbed.models.student.Student.fit`), its ridge penalty chosen and its quality
   measured on the last ``holdout`` fraction of every series: the report's
   correlation is between the Student's score and the Teacher's pseudo-label (the
   Teacher's score smoothed as above) on those held-out windows, which share no
   sample with the windows the ridge was fitted on (the final ridge then uses all).

Examples
--------
>>> import numpy as np
>>> from faultbed.models.teacher import make_teacher
>>> x = np.random.default_rng(0).normal(size=(400, 2))
>>> t = make_teacher("pca", ("a", "b"), window=8).fit([x], seed=0)
>>> cfg = StudentConfig(window=20, n_kernels=84, stride=4)
>>> s, rep = distill([x], t, n_aug=1, config=cfg, seed=0)
>>> s.channels, rep.n_series
(('a', 'b'), 2)
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from faultbed.models.augment import augment
from faultbed.models.pseudolabels import pseudo_labels_many
from faultbed.models.student import Student, StudentConfig

__all__ = ["DistillReport", "compress_scores", "distill", "pseudo_targets", "ranking_agreement"]


@dataclass
class DistillReport:
    """What a distillation did and how well the Student follows the Teacher.

    Attributes
    ----------
    n_originals, n_aug, n_series : int
        Training series given, copies per series, series fitted on (originals + copies).
    n_extra : int
        Extra (simulation-driven) series fitted on.
    n_steps : int
        Steps over all fitted series.
    n_segments : int
        Injected anomaly segments over all copies.
    smooth : int
        Rolling-mean length of the pseudo-labels.
    score_transform : str
        Compression of the Teacher's scores ("log" or "none").
    max_weight : float or None
        Cap on gamma.
    heldout_pearson, heldout_spearman : float
        Student score vs Teacher pseudo-label on the held-out windows.
    n_heldout : int
        Held-out windows.
    train_pearson : float
        The same on every window, with the final Student.
    seconds : dict
        Wall time per stage (augment, teacher, fit).
    student_fit : dict
        The Student's ``fit_info``.
    """

    n_originals: int
    n_aug: int
    n_series: int
    n_steps: int
    n_extra: int
    n_segments: int
    smooth: int
    score_transform: str
    max_weight: float | None
    heldout_pearson: float
    heldout_spearman: float
    n_heldout: int
    train_pearson: float
    seconds: dict[str, float] = field(default_factory=dict)
    student_fit: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> str:
        """One line for a log."""
        return (
            f"Student vs Teacher on {self.n_heldout:,} held-out windows: Pearson "
            f"{self.heldout_pearson:.3f}, Spearman {self.heldout_spearman:.3f} "
            f"({self.n_originals} series + {self.n_originals * self.n_aug} augmented copies"
            + (f" + {self.n_extra} simulated copies" if self.n_extra else "")
            + f", {self.n_steps:,} steps)"
        )


def distill(
    series: Sequence[np.ndarray],
    teacher: Any,
    *,
    n_aug: int = 6,
    config: StudentConfig | None = None,
    seed: int = 0,
    smooth: int | None = None,
    holdout: float = 0.2,
    score_transform: str = "log",
    max_weight: float | None = math.exp(3.0),
    extra: Sequence[np.ndarray] = (),
    progress: bool = False,
) -> tuple[Student, DistillReport]:
    """Distil ``teacher`` into a Student on nominal training ``series`` (module notes).

    Parameters
    ----------
    series : sequence of (T, C) arrays
        Nominal training recordings, columns in ``teacher.channels`` order.
    teacher : Teacher
        A fitted Teacher (:mod:`faultbed.models.teacher`).
    n_aug : int
        Augmented copies per series (0 = originals only).
    config : StudentConfig, optional
        Student settings; its ``channels`` must be empty or the Teacher's.
    seed : int
        Seeds the augmentation and the Student (independent streams).
    smooth : int, optional
        Pseudo-label rolling-mean length; default ``config.window // 2``.
    holdout : float
        Held-out fraction at the end of every series, in (0, 0.5].
    score_transform : {"log", "none"}
        Compression of the Teacher's scores before the pseudo-labels (module notes).
    max_weight : float or None
        Cap on gamma (>= 1); None: the paper's weights unchanged.
    extra : sequence of (T, C) arrays
        More training series, scored by the Teacher like the rest and never
        augmented again: the simulation-driven copies (physical faults of other kinds
        than those under test, simulated by the caller; models sees only arrays).
    progress : bool
        Progress bars on stderr.
    """
    cfg = config if config is not None else StudentConfig()
    channels = tuple(teacher.channels)
    if cfg.channels and tuple(cfg.channels) != channels:
        raise ValueError(
            f"Student channels {list(cfg.channels)} differ from the Teacher's {list(channels)}"
        )
    if int(n_aug) != n_aug or n_aug < 0:
        raise ValueError(f"n_aug must be an integer >= 0, got {n_aug}")
    if not 0.0 < holdout <= 0.5:
        raise ValueError(f"holdout must be in (0, 0.5], got {holdout}")
    if len(series) == 0:
        raise ValueError("distill: no training series")
    _check_target_options(score_transform, max_weight)
    smooth = max(1, cfg.window // 2) if smooth is None else int(smooth)
    need = max(cfg.window, int(getattr(teacher, "min_length", 1)))
    xs = []
    for i, x in enumerate(series):
        x = np.asarray(x, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != len(channels):
            raise ValueError(
                f"series {i}: shape {x.shape}, expected (T, {len(channels)}) for the "
                f"Teacher's channels"
            )
        if x.shape[0] < need:
            raise ValueError(f"series {i}: {x.shape[0]} steps, shorter than the window {need}")
        xs.append(x)
    more = []
    for i, x in enumerate(extra):
        x = np.asarray(x, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != len(channels) or x.shape[0] < need:
            raise ValueError(
                f"extra series {i}: shape {x.shape}, expected (T >= {need}, {len(channels)})"
            )
        more.append(x)
    seq_aug, seq_student = np.random.SeedSequence(seed).spawn(2)
    aug_seeds = [int(s.generate_state(1)[0]) for s in seq_aug.spawn(len(xs))]

    t0 = time.perf_counter()
    corpus: list[np.ndarray] = []
    n_segments = 0
    for x, s in zip(xs, aug_seeds, strict=True):
        corpus.append(x)
        if n_aug:
            for a in augment(x, int(n_aug), s):
                corpus.append(a.data)
                n_segments += len(a.segments)
    corpus += more
    t1 = time.perf_counter()

    it: Any = corpus
    if progress:
        from tqdm.autonotebook import tqdm

        it = tqdm(corpus, desc="Teacher scores", leave=False)
    scores = [np.asarray(teacher.score(x), dtype=np.float64) for x in it]
    t2 = time.perf_counter()
    pairs = pseudo_targets(scores, smooth, score_transform=score_transform, max_weight=max_weight)
    ys = [y for y, _ in pairs]
    gs = [g for _, g in pairs]

    cfg = dataclasses.replace(cfg, channels=channels)
    student_seed = int(seq_student.generate_state(1)[0] >> 1)
    student = Student.fit(
        corpus, ys, gs, cfg, seed=student_seed, holdout=holdout, progress=progress
    )
    t3 = time.perf_counter()
    info = student.fit_info
    report = DistillReport(
        n_originals=len(xs),
        n_aug=int(n_aug),
        n_extra=len(more),
        n_series=len(corpus),
        n_steps=int(sum(x.shape[0] for x in corpus)),
        n_segments=n_segments,
        smooth=smooth,
        score_transform=score_transform,
        max_weight=max_weight,
        heldout_pearson=float(info.get("heldout_pearson", np.nan)),
        heldout_spearman=float(info.get("heldout_spearman", np.nan)),
        n_heldout=int(info.get("n_heldout", 0)),
        train_pearson=float(info.get("train_pearson", np.nan)),
        seconds={"augment": t1 - t0, "teacher": t2 - t1, "fit": t3 - t2},
        student_fit=dict(info),
    )
    return student, report


def compress_scores(scores: Sequence[np.ndarray]) -> list[np.ndarray]:
    """``log1p((s - min) / (median - min))`` with the corpus minimum and median.

    Monotone; identity (a copy) when the scores have no spread.

    Examples
    --------
    >>> [a.round(3).tolist() for a in compress_scores([np.array([0.0, 1.0, 1000.0])])]
    [[0.0, 0.693, 6.909]]
    """
    allv = np.concatenate([np.asarray(s, dtype=np.float64) for s in scores])
    lo, med = float(allv.min()), float(np.median(allv))
    if not med - lo > 0:
        return [np.array(s, dtype=np.float64) for s in scores]
    return [np.log1p((np.asarray(s, dtype=np.float64) - lo) / (med - lo)) for s in scores]


def pseudo_targets(
    scores: Sequence[np.ndarray],
    smooth: int,
    *,
    score_transform: str = "log",
    max_weight: float | None = math.exp(3.0),
) -> list[tuple[np.ndarray, np.ndarray]]:
    """The Student's targets and weights from Teacher scores, exactly as :func:`distill`
    makes them: optional compression, pseudo-labels with one corpus-wide scale, capped
    gamma. For a baseline that must learn the very same targets.

    Examples
    --------
    >>> (y, g), = pseudo_targets([np.array([1.0, 1.0, 1.0, 50.0])], 1, max_weight=2.0)
    >>> y.round(2).tolist(), g.tolist()
    ([-0.58, -0.58, -0.58, 1.73], [1.0, 1.0, 1.0, 2.0])
    """
    _check_target_options(score_transform, max_weight)
    if score_transform == "log":
        scores = compress_scores(scores)
    pairs, _ = pseudo_labels_many(scores, smooth)
    if max_weight is None:
        return pairs
    return [(y, np.minimum(g, max_weight)) for y, g in pairs]


def ranking_agreement(
    student: np.ndarray, teacher: np.ndarray, label: np.ndarray, *, top: float = 0.1
) -> dict[str, float]:
    """How much of the Teacher's ranking a Student's scores keep, split by ground truth.

    The Spearman rank correlation over all steps mixes two things: the order of the
    fault steps against the nominal ones, and the order *among* nominal steps, where
    a Teacher's score varies for reasons no Student trained on other missions can
    predict (docs/teachers.md, "Does the Student keep the Teacher's ranking?").

    Parameters
    ----------
    student, teacher : (T,) arrays
        Scores of the same steps; pairs with a non-finite value are left out.
    label : (T,) array
        Ground truth, non-zero on fault steps.
    top : float
        Fraction of the Teacher's highest-scored steps ``top_auroc`` asks about.

    Returns
    -------
    dict
        ``all``, ``fault``, ``nominal``: Spearman on all, fault-only and nominal-only
        steps (NaN with fewer than 3 steps or a constant input); ``top_auroc``: AUROC
        of the Student's score for the Teacher's top ``top`` fraction against the rest
        (ties count half); ``nominal_blind``: the all-step Spearman of a score equal to
        the Teacher's on fault steps and carrying none of its order among the nominal
        ones (its nominal values permuted, seeded): what a Student perfect on faults
        and blind among nominal steps would reach.

    Examples
    --------
    >>> t = np.arange(10.0)
    >>> lab = (t >= 7).astype(int)
    >>> r = ranking_agreement(t.copy(), t, lab)
    >>> [round(r[k], 3) for k in ("all", "fault", "top_auroc")]
    [1.0, 1.0, 1.0]
    >>> round(ranking_agreement(-t, t, lab)["all"], 3)
    -1.0
    """
    from scipy.stats import rankdata

    s = np.asarray(student, dtype=np.float64)
    t = np.asarray(teacher, dtype=np.float64)
    lab = np.asarray(label)
    if not s.shape == t.shape == lab.shape or s.ndim != 1:
        raise ValueError(
            f"ranking_agreement: shapes {s.shape}, {t.shape}, {lab.shape} must be one (T,)"
        )
    if not 0.0 < top < 1.0:
        raise ValueError(f"ranking_agreement: top must be in (0, 1), got {top}")
    ok = np.isfinite(s) & np.isfinite(t)
    s, t, fault = s[ok], t[ok], lab[ok] != 0
    out = {
        "all": _rank_corr(s, t),
        "fault": _rank_corr(s[fault], t[fault]),
        "nominal": _rank_corr(s[~fault], t[~fault]),
        "top_auroc": float("nan"),
        "nominal_blind": float("nan"),
    }
    if t.size:
        pos = t >= np.quantile(t, 1.0 - top)
        n_p, n_n = int(pos.sum()), int((~pos).sum())
        if n_p and n_n:
            r = rankdata(s)
            out["top_auroc"] = float((r[pos].sum() - n_p * (n_p + 1) / 2) / (n_p * n_n))
        blind = t.copy()
        idx = np.flatnonzero(~fault)
        blind[idx] = t[np.random.default_rng(0).permutation(idx)]
        out["nominal_blind"] = _rank_corr(blind, t)
    return out


def _rank_corr(a: np.ndarray, b: np.ndarray) -> float:
    from scipy.stats import spearmanr

    if a.size < 3 or np.std(a) == 0 or np.std(b) == 0:
        return float("nan")
    return float(spearmanr(a, b).statistic)


def _check_target_options(score_transform: str, max_weight: float | None) -> None:
    if score_transform not in ("log", "none"):
        raise ValueError(f"score_transform must be 'log' or 'none', got {score_transform!r}")
    if max_weight is not None and not max_weight >= 1.0:
        raise ValueError(f"max_weight must be >= 1 or None, got {max_weight}")
