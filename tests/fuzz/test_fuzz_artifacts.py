"""Fuzz the artifact loaders: Student ``.npz``, PCA Teacher ``pca.npz``, TSPulse weights.

Truncated, bit-flipped, foreign and tampered files must load (a harmless change) or
fail with one ValueError/OSError naming the file, never another exception, and the
file must be unchanged afterwards. The concrete bad files of the input audit are kept
below as a regular corpus, with the non-finite score rule (a NaN inside a Teacher is
the worst score, never a normal one).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest
from faultbed.models.student import Student, StudentConfig
from faultbed.models.teacher import load_teacher, make_teacher
from faultbed.models.teacher.artifact import WORST_SCORE, finite_scores
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.fuzz.conftest import FUZZ, HEAVY

CHANNELS = ("a", "b", "c")


def series(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.arange(n)[:, None] / 50.0
    x = np.sin(2 * np.pi * t * [0.3, 0.11, 0.05] + rng.uniform(0, 6, 3))
    return x + 0.05 * rng.normal(size=(n, 3))


@pytest.fixture(scope="module")
def student_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    xs = [series(700, s) for s in range(2)]
    ys = [np.convolve((np.abs(x[:, 0]) > 0.9).astype(float), np.ones(5) / 5, "same") for x in xs]
    gs = [np.exp(y) for y in ys]
    cfg = StudentConfig(window=30, n_kernels=84, stride=2, channels=CHANNELS)
    student = Student.fit(xs, ys, gs, cfg, holdout=0.2)
    return student.save(tmp_path_factory.mktemp("student") / "student.npz")


@pytest.fixture(scope="module")
def pca_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    teacher = make_teacher("pca", CHANNELS, window=8).fit([series(1500, 5)], seed=0)
    out = tmp_path_factory.mktemp("pca") / "teacher"
    teacher.save(out)
    return out


def mutate(data: bytes, draw: st.DrawFn) -> bytes:
    """Truncate, flip bits, overwrite or splice junk into ``data``."""
    out = bytearray(data)
    for _ in range(draw(st.integers(1, 3))):
        op = draw(st.sampled_from(["truncate", "flip", "junk", "zero"]))
        i = draw(st.integers(0, max(len(out) - 1, 0)))
        if op == "truncate":
            del out[i:]
        elif op == "flip" and out:
            out[i] ^= 1 << draw(st.integers(0, 7))
        elif op == "junk":
            out[i:i] = draw(st.binary(min_size=1, max_size=64))
        elif out:
            out[i : i + draw(st.integers(1, 64))] = b"\x00" * min(64, len(out) - i)
    return bytes(out)


mutations = st.data()


def expect_clean_outcome(load, path: Path) -> None:
    """``load(path)`` succeeds or raises one-line ValueError/OSError naming ``path``."""
    before = path.read_bytes()
    try:
        load(path)
    except (ValueError, OSError) as exc:
        message = str(exc)
        assert "\n" not in message, message
        assert str(path) in message, message
    assert path.read_bytes() == before


def check_student_bytes(original: Path, data: st.DataObject) -> None:
    mutant = mutate(original.read_bytes(), data.draw)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "student.npz"
        path.write_bytes(mutant)
        expect_clean_outcome(Student.load, path)


@FUZZ
@given(data=mutations)
def test_mutated_student_files(student_file: Path, data: st.DataObject) -> None:
    check_student_bytes(student_file, data)


@st.composite
def tampered_arrays(draw: st.DrawFn, arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    out = dict(arrays)
    key = draw(st.sampled_from(sorted(out)))
    a = out[key]
    op = draw(st.sampled_from(["nan", "inf", "dtype", "shape", "empty", "scale", "drop"]))
    if op in ("nan", "inf") and a.dtype.kind == "f" and a.size:
        b = a.copy()
        b.flat[draw(st.integers(0, a.size - 1))] = np.nan if op == "nan" else np.inf
        out[key] = b
    elif op == "dtype" and a.dtype.kind in "fiu":
        out[key] = a.astype(draw(st.sampled_from([np.float32, np.int64, np.float64, np.uint8])))
    elif op == "shape" and a.ndim:
        out[key] = a.reshape(-1)[: max(a.size - 1, 0)]
    elif op == "empty":
        out[key] = np.zeros((0,) * max(a.ndim, 1), dtype=a.dtype)
    elif op == "scale" and a.dtype.kind == "f":
        out[key] = a * draw(st.sampled_from([-1.0, 0.0, 1e300, 2.0]))
    elif op == "drop":
        del out[key]
    return out


@FUZZ
@given(data=mutations)
def test_tampered_student_arrays(student_file: Path, data: st.DataObject) -> None:
    arrays = dict(np.load(student_file, allow_pickle=False))
    tampered = data.draw(tampered_arrays(arrays))
    try:
        Student.from_arrays(tampered)
    except ValueError as exc:
        assert "\n" not in str(exc)


@pytest.mark.exact
@FUZZ
@given(data=mutations)
def test_mutated_pca_teacher_files(pca_dir: Path, data: st.DataObject) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        copy = Path(tmp) / "teacher"
        shutil.copytree(pca_dir, copy)
        name = data.draw(st.sampled_from(["pca.npz", "faultbed.json"]))
        (copy / name).write_bytes(mutate((pca_dir / name).read_bytes(), data.draw))
        before = (copy / name).read_bytes()
        try:
            load_teacher(copy)
        except (ValueError, OSError) as exc:
            assert "\n" not in str(exc) and str(copy) in str(exc), str(exc)
        assert (copy / name).read_bytes() == before


@pytest.mark.slow
@HEAVY
@given(data=mutations)
def test_heavy_fuzz_of_student_files(student_file: Path, data: st.DataObject) -> None:
    """Many more mutated Student files (``pytest -m slow``)."""
    check_student_bytes(student_file, data)


# -- the corpus: concrete bad Student files --------------------------------------------
def _tamper(arrays: dict[str, np.ndarray], case: str) -> dict[str, np.ndarray]:
    out = {k: v.copy() for k, v in arrays.items()}
    P = out["rls.P"]
    if case == "asymmetric_P":
        P[0, 1] += 0.1 * abs(P[0, 1]) + 1e-3
    elif case == "not_positive_definite_P":
        P[:] = -P
    elif case == "indefinite_P":
        P[0, 0] = -abs(P[0, 0])
    elif case == "nan_in_P":
        P[1, 1] = np.nan
    elif case == "nan_in_w":
        out["rls.w"][0] = np.nan
    elif case == "lam_above_one":
        out["rls.scalars"][0] = 1.5
    elif case == "beta_one":
        out["rls.scalars"][2] = 1.0
    elif case == "kappa_inf":
        out["rls.scalars"][4] = np.inf
    elif case == "negative_sigma2":
        out["rls.scalars"][1] = -1.0
    elif case == "fractional_n_updates":
        out["rls.scalars"][5] = 2.5
    return out


STUDENT_CORPUS = {
    "asymmetric_P": "'rls.P' is not symmetric",
    "not_positive_definite_P": "'rls.P' is not positive definite",
    "indefinite_P": "'rls.P' is not positive definite",
    "nan_in_P": "'rls.P' holds non-finite",
    "nan_in_w": "'rls.w' holds non-finite",
    "lam_above_one": "lam must lie in (0, 1]",
    "beta_one": "beta must lie in [0, 1)",
    "kappa_inf": "kappa must be finite",
    "negative_sigma2": "sigma2",
    "fractional_n_updates": "n_updates",
}


@pytest.mark.parametrize("case", sorted(STUDENT_CORPUS))
def test_student_head_invariants_checked_on_load(
    student_file: Path, tmp_path: Path, case: str
) -> None:
    arrays = dict(np.load(student_file, allow_pickle=False))
    path = tmp_path / f"{case}.npz"
    with open(path, "wb") as f:
        np.savez(f, **_tamper(arrays, case))
    with pytest.raises(ValueError) as info:
        Student.load(path)
    message = str(info.value)
    assert message.startswith(str(path)) and STUDENT_CORPUS[case] in message, message


@pytest.mark.exact
@pytest.mark.parametrize("keep", [0.0, 0.1, 0.5, 0.99])
def test_truncated_student_file(student_file: Path, tmp_path: Path, keep: float) -> None:
    data = student_file.read_bytes()
    path = tmp_path / "cut.npz"
    path.write_bytes(data[: int(len(data) * keep)])
    with pytest.raises(ValueError, match="not a readable") as info:
        Student.load(path)
    assert str(info.value).startswith(str(path))


@pytest.mark.exact
@pytest.mark.parametrize("keep", [0.0, 0.3, 0.9])
def test_truncated_pca_file(pca_dir: Path, tmp_path: Path, keep: float) -> None:
    copy = tmp_path / "teacher"
    shutil.copytree(pca_dir, copy)
    data = (copy / "pca.npz").read_bytes()
    (copy / "pca.npz").write_bytes(data[: int(len(data) * keep)])
    with pytest.raises(ValueError, match=r"pca\.npz"):
        load_teacher(copy)


def test_pca_file_with_an_extra_array_is_refused(pca_dir: Path, tmp_path: Path) -> None:
    copy = tmp_path / "teacher"
    shutil.copytree(pca_dir, copy)
    arrays = dict(np.load(copy / "pca.npz"))
    np.savez(copy / "pca.npz", **arrays, extra=np.zeros(3))
    with pytest.raises(ValueError, match="unexpected array 'extra'"):
        load_teacher(copy)


def test_non_finite_scores_are_the_worst() -> None:
    s = finite_scores(np.array([0.0, 1.0, np.nan, np.inf, -np.inf]))
    assert s.tolist() == [0.0, 1.0, WORST_SCORE, WORST_SCORE, WORST_SCORE]


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@pytest.mark.parametrize("spike", [1e30, 1e200, 1e308])
def test_pca_spike_scores_above_everything(pca_dir: Path, spike: float) -> None:
    teacher = load_teacher(pca_dir)
    x = series(600, 9)
    clean = teacher.score(x)
    x[300, 1] = spike
    s = teacher.score(x)
    assert np.all(np.isfinite(s))
    assert s[300] > clean.max()
    # Only the windows around the spike move; the rest of the series scores as before.
    np.testing.assert_allclose(s[:200], clean[:200])
    np.testing.assert_allclose(s[400:], clean[400:])


# -- the TSPulse Teacher's weights ---------------------------------------------------------
def tiny_tspulse():
    from tsfm_public.models.tspulse import TSPulseConfig

    config = TSPulseConfig(
        context_length=64,
        patch_length=8,
        patch_stride=8,
        d_model=8,
        decoder_d_model=8,
        num_layers=1,
        decoder_num_layers=1,
        patch_register_tokens=2,
        fuse_fft=True,
        scaling=None,
        fft_applied_on="raw_ts",
    )
    return make_teacher(
        "tspulse", CHANNELS, model_config=config, max_steps=5, batch_size=32, device="cpu"
    )


@pytest.fixture(scope="module")
def tsp_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    pytest.importorskip("tsfm_public")
    teacher = tiny_tspulse().fit([series(800, 3)], seed=0)
    out = tmp_path_factory.mktemp("tspulse") / "teacher"
    teacher.save(out)
    return out


def _weights_case(case: str, path: Path) -> None:
    """Rewrite ``path`` (model.safetensors) into one of the audit's bad files."""
    import torch
    from safetensors.torch import load_file, save_file

    if case.startswith("truncated"):
        data = path.read_bytes()
        keep = {"truncated_header": 5, "truncated_half": len(data) // 2}.get(case, len(data) - 1)
        path.write_bytes(data[:keep])
        return
    tensors = load_file(str(path))
    first = sorted(tensors)[0]
    if case == "foreign":
        tensors = {"encoder.weight": torch.zeros(4, 4), "decoder.bias": torch.ones(4)}
    elif case == "missing_tensor":
        del tensors[first]
    elif case == "extra_tensor":
        tensors["extra.weight"] = torch.zeros(2)
    elif case == "wrong_shape":
        tensors[first] = torch.zeros(*[d + 1 for d in tensors[first].shape])
    elif case == "wrong_dtype":
        tensors[first] = tensors[first].double()
    elif case == "nan_weight":
        tensors[first] = tensors[first].clone()
        tensors[first].view(-1)[0] = float("nan")
    save_file(tensors, str(path))


WEIGHTS_CORPUS = {
    "truncated_header": "not a readable safetensors file",
    "truncated_half": "not a readable safetensors file",
    "truncated_last_byte": "not a readable safetensors file",
    "foreign": "missing",
    "missing_tensor": "1 tensor(s) missing",
    "extra_tensor": "unexpected tensor(s), first 'extra.weight'",
    "wrong_shape": "has shape",
    "wrong_dtype": "torch.float64, expected torch.float32",
    "nan_weight": "holds non-finite values",
}


@pytest.mark.parametrize("case", sorted(WEIGHTS_CORPUS))
def test_tspulse_weights_must_match_the_model_exactly(
    tsp_dir: Path, tmp_path: Path, case: str
) -> None:
    copy = tmp_path / "teacher"
    shutil.copytree(tsp_dir, copy)
    weights = copy / "model.safetensors"
    _weights_case(case, weights)
    with pytest.raises(ValueError) as info:
        load_teacher(copy)
    message = str(info.value)
    assert str(weights) in message and WEIGHTS_CORPUS[case] in message, message
    assert "\n" not in message


def test_tspulse_spike_scores_above_everything(tsp_dir: Path) -> None:
    teacher = load_teacher(tsp_dir)
    x = series(400, 8)
    clean = teacher.score(x)
    x[200, 0] = 1e30  # overflows float32 inside the model: NaN there
    s = teacher.score(x)
    assert np.all(np.isfinite(s))
    assert s[200] > clean.max()


@pytest.mark.exact
@pytest.mark.timeout(600)
@settings(
    FUZZ, max_examples=min(FUZZ.max_examples, int(os.environ.get("FAULTBED_FUZZ_TSPULSE", 12)))
)  # each load builds a model
@given(data=mutations)
def test_mutated_tspulse_weights(tsp_dir: Path, data: st.DataObject) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        copy = Path(tmp) / "teacher"
        shutil.copytree(tsp_dir, copy)
        name = data.draw(st.sampled_from(["model.safetensors", "config.json", "faultbed.json"]))
        target = copy / name
        target.write_bytes(mutate(target.read_bytes(), data.draw))
        before = target.read_bytes()
        try:
            load_teacher(copy)
        except (ValueError, OSError) as exc:
            assert "\n" not in str(exc) and str(copy) in str(exc), str(exc)
        assert target.read_bytes() == before
