"""faultbed.columns: Arrow <-> NumPy without pyarrow's pandas bridge, checked against
pyarrow's own conversions."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pyarrow as pa
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from faultbed.columns import from_numpy, repeated_string, to_numpy

DTYPES = [np.float64, np.float32, np.int8, np.int32, np.int64, np.uint8, np.bool_]


@pytest.mark.exact
@settings(max_examples=60, deadline=None)
@given(
    data=st.data(),
    dtype=st.sampled_from(DTYPES),
    n=st.integers(0, 70),
)
def test_round_trip_and_slices_match_pyarrow(data, dtype, n: int) -> None:
    values = data.draw(hnp.arrays(dtype, n))
    col = from_numpy(values)
    ref = pa.array(values)  # pyarrow's own conversion as the reference
    assert col.type == ref.type and col.null_count == ref.null_count == 0
    if dtype is not np.bool_:  # the same bytes (NaN payloads included)
        assert col.buffers()[1].to_pybytes() == ref.buffers()[1].to_pybytes()
    np.testing.assert_array_equal(ref.to_numpy(zero_copy_only=False), to_numpy(col))
    a = data.draw(st.integers(0, n))
    b = data.draw(st.integers(a, n))
    part = col.slice(a, b - a)  # a non-zero offset into the buffers
    got = to_numpy(part)
    assert got.dtype == values.dtype
    np.testing.assert_array_equal(got, part.to_numpy(zero_copy_only=False))
    np.testing.assert_array_equal(got, values[a:b])


@pytest.mark.exact
def test_chunked_columns_concatenate_and_nulls_are_refused_or_nan() -> None:
    chunked = pa.chunked_array([pa.array([1.0, 2.0]), pa.array([3.0])])
    assert to_numpy(chunked).tolist() == [1.0, 2.0, 3.0]
    assert to_numpy(pa.chunked_array([], type=pa.int8())).dtype == np.int8
    with_null = pa.array([1.0, None, 3.0]).slice(1)
    with pytest.raises(ValueError, match="1 missing values"):
        to_numpy(with_null)
    got = to_numpy(with_null, missing_as_nan=True)
    np.testing.assert_array_equal(got, with_null.to_numpy(zero_copy_only=False))
    with pytest.raises(ValueError, match="missing"):  # NaN only exists in floating point
        to_numpy(pa.array([1, None], type=pa.int8()), missing_as_nan=True)


def test_other_types_are_refused_with_their_name() -> None:
    with pytest.raises(TypeError, match="string"):
        to_numpy(pa.array(["a"]))
    with pytest.raises(TypeError, match="cannot be an Arrow double"):
        from_numpy(np.arange(3), pa.float64())
    with pytest.raises(ValueError, match="1-D"):
        from_numpy(np.zeros((2, 2)))


def test_repeated_string_matches_pyarrow() -> None:
    for value, n in (("mission-0", 3), ("", 2), ("é", 1), ("x", 0)):
        assert repeated_string(value, n).equals(pa.array([value] * n, type=pa.string()))


def test_the_online_session_never_imports_pandas(tmp_path) -> None:
    """What the module is for: `faultbed online` reads recordings (and a calibration
    recording) and writes scores.parquet without pandas in the process (its memory
    budget)."""
    from faultbed.models.student import Student, StudentConfig
    from faultbed.scenarios.recording import Recording, time_base

    rng = np.random.default_rng(0)
    x = rng.normal(size=(400, 2))
    cfg = StudentConfig(window=20, n_kernels=84, seed=0, channels=("a", "b"))
    Student.fit([x], [x[:, 0]], [np.ones(400)], cfg).save(tmp_path / "s.npz")
    lab = (np.arange(400) >= 300).astype(np.int8)
    fault = ["bias" if v else "" for v in lab]
    Recording(time_base(400), x, ("a", "b"), lab, fault, {"faults": []}).write(
        tmp_path / "r.parquet"
    )
    code = f"""
import sys
from pathlib import Path
from faultbed.detector.online.session import run_online
d = Path({str(tmp_path)!r})
opts = {{"strategy": "uncertainty", "tau": None, "tau_quantile": 0.5, "p": 0.01,
        "operator": "oracle", "flip_prob": 0.0, "delay_s": 0.0, "budget": None,
        "checkpoint_every": 100, "seed": 0, "fast": False}}
s = run_online(d / "s.npz", [d / "r.parquet"], d / "out", opts, calibration=[d / "r.parquet"])
assert s["interventions"] > 0 and (d / "out" / "scores.parquet").is_file()
print("pandas" in sys.modules)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().splitlines()[-1] == "False"


def test_sparse_strings_match_pyarrow() -> None:
    from faultbed.columns import sparse_strings

    for values, n in (({}, 3), ({0: "a"}, 1), ({1: "é b", 4: "", 5: "xyz"}, 6), ({}, 0)):
        want = pa.array([values.get(i) for i in range(n)], type=pa.string())
        got = sparse_strings(values, n)
        assert got.equals(want) and got.null_count == n - len(values)
    with pytest.raises(ValueError, match=r"rows must lie in 0\.\.2"):
        sparse_strings({3: "x"}, 3)
