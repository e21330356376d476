"""check_teacher passes every registered Teacher kind and catches each broken rule."""

from __future__ import annotations

import numpy as np
import pytest
from faultbed.models.teacher import independent_channels, teacher_class, teacher_kinds
from faultbed.models.teacher.checks import check_teacher
from faultbed.models.teacher.pca import PCATeacher
from faultbed.scenarios.schema import load_scenario

BUILTIN = ("tspulse", "pca", "ensemble", "residual")


def _tiny_tspulse() -> dict:
    pytest.importorskip("tsfm_public")
    from tsfm_public.models.tspulse import TSPulseConfig

    config = TSPulseConfig(
        context_length=64, patch_length=8, patch_stride=8, d_model=8, decoder_d_model=8,
        num_layers=1, decoder_num_layers=1, patch_register_tokens=2, fuse_fft=True,
        scaling=None, fft_applied_on="raw_ts",
    )  # fmt: skip
    return dict(model_config=config, max_steps=20, batch_size=32, eval_every=10, device="cpu")


@pytest.fixture(scope="module")
def nominal():
    """Short nominal missions on the Teachers' channels (the residual Teacher's input)."""
    recs = [load_scenario("nominal").with_duration(20.0).simulate(s) for s in (11, 12, 13, 14)]
    kept = independent_channels(recs[0].channels)
    cols = [recs[0].channels.index(c) for c in kept]
    return kept, [r.data[:, cols] for r in recs]


def test_the_builtin_kinds_are_all_checked():
    assert set(BUILTIN) <= set(teacher_kinds())


@pytest.mark.parametrize("kind", BUILTIN)
def test_every_builtin_teacher_keeps_the_contract(kind, nominal):
    cls = teacher_class(kind)
    if kind == "residual":
        channels, data = nominal
        check_teacher(cls, channels=channels, series=data[:3], test=data[3])
    elif kind == "pca":
        check_teacher(cls, window=8)
    elif kind == "tspulse":
        check_teacher(cls, **_tiny_tspulse())
    else:
        check_teacher(cls, tspulse=_tiny_tspulse(), pca={"window": 8})


def test_the_documented_example_keeps_the_contract(monkeypatch):
    from faultbed.models.teacher import registry

    from tests.models.test_teacher_registry import register_doc_example

    monkeypatch.setattr(registry.TEACHERS, "entries", dict(registry.TEACHERS.entries))
    check_teacher(register_doc_example())


class Unseeded(PCATeacher):
    """Fits on a random half of the windows, from the global generator."""

    kind = "pca"

    def fit(self, series, *, seed, time_budget_s=None, progress=False):
        pick = np.random.default_rng().random(len(series)) < 2  # keeps all, but shifts
        shift = np.random.default_rng().normal()
        return super().fit([x + shift for x, p in zip(series, pick, strict=True)], seed=seed)


class ForgetsOnSave(PCATeacher):
    kind = "pca"

    @classmethod
    def load(cls, directory):
        t = super().load(directory)
        t.components_ = t.components_[:1]  # keeps one principal component of many
        return t


class ReturnsNone(PCATeacher):
    kind = "pca"

    def fit(self, series, **kw):
        super().fit(series, **kw)


class NaNScores(PCATeacher):
    kind = "pca"

    def score(self, x):
        s = super().score(x)
        s[0] = np.nan
        return s


class AnyWidth(PCATeacher):
    kind = "pca"

    def score(self, x):
        return super().score(x[:, : len(self.channels)])


@pytest.mark.parametrize(
    ("cls", "needle"),
    [
        (Unseeded, "two fits from the same seed score differently"),
        (ForgetsOnSave, "loaded from save() scores differently"),
        (ReturnsNone, "fit() must return the Teacher itself"),
        (NaNScores, "non-finite"),
        (AnyWidth, "with 5 channels instead of 4 must raise ValueError"),
    ],
)
def test_each_broken_rule_is_named(cls, needle):
    with pytest.raises(AssertionError) as err:
        check_teacher(cls, window=8)
    assert needle in str(err.value) and cls.__qualname__ in str(err.value)
