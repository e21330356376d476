"""faultbed.files (the one atomic write), faultbed.checks (the value checks) and
faultbed.memory (freed memory given back)."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest

from faultbed.checks import check_int, check_number, is_finite_number, is_number
from faultbed.files import atomic_path, remove_stale_temp_files, write_bytes, write_text


@pytest.mark.exact
def test_write_replaces_whole_and_leaves_no_temp(tmp_path: Path) -> None:
    target = tmp_path / "a.bin"
    target.write_bytes(b"old")
    write_bytes(target, b"new")
    assert target.read_bytes() == b"new"
    assert [p.name for p in tmp_path.iterdir()] == ["a.bin"]


@pytest.mark.parametrize("error", [RuntimeError("boom"), KeyboardInterrupt()])
def test_a_failed_write_keeps_the_old_file(tmp_path: Path, error: BaseException) -> None:
    target = tmp_path / "a.txt"
    target.write_text("old")
    with pytest.raises(type(error)), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise error
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["a.txt"]


def test_missing_folder_is_one_line_naming_the_path(tmp_path: Path) -> None:
    target = tmp_path / "nodir" / "f.txt"
    with pytest.raises(OSError, match=r"nodir/f.txt: folder .*nodir does not exist"):
        write_text(target, "x")


def test_os_errors_inside_name_the_target(tmp_path: Path) -> None:
    target = tmp_path / "f.txt"
    with (
        pytest.raises(OSError, match=r"f.txt: cannot write the thing"),
        atomic_path(target, what="the thing"),
    ):
        raise PermissionError(13, "Permission denied")
    assert not target.exists()


def test_new_files_respect_the_umask(tmp_path: Path) -> None:
    old = os.umask(0o027)
    try:
        path = write_text(tmp_path / "f.txt", "x")
    finally:
        os.umask(old)
    assert path.stat().st_mode & 0o777 == 0o640


def test_the_temp_name_carries_the_writer_pid(tmp_path: Path) -> None:
    with atomic_path(tmp_path / "f.parquet") as tmp:
        assert tmp.name.startswith(f".f.parquet.{os.getpid()}.") and tmp.name.endswith(".tmp")
        tmp.write_text("x")
        # a live writer's temp file is not stale
        assert remove_stale_temp_files(tmp_path, ["f.parquet"]) == []
        assert tmp.exists()


@pytest.mark.parametrize("value", [1, 2.5, np.int64(3), np.float32(0.5)])
def test_numbers(value) -> None:
    assert is_number(value) and is_finite_number(value)


@pytest.mark.parametrize("value", [True, np.bool_(False), "1", None, [1]])
def test_not_numbers(value) -> None:
    assert not is_number(value)


def test_non_finite_is_a_number_but_not_finite() -> None:
    assert is_number(math.nan) and not is_finite_number(math.inf)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("n", True, 1), "n: expected an integer >= 1, got True"),
        (("n", 2.0, 1), "n: expected an integer >= 1, got 2.0"),
        (("seed", -1, 0), "seed: expected an integer >= 0, got -1"),
        (("count", 10**10, 1, 10**6), "count: expected an integer in [1, 1,000,000], got"),
    ],
)
def test_check_int_refuses(args, message: str) -> None:
    with pytest.raises(ValueError, match=r"^" + message.replace("[", r"\[").replace("]", r"\]")):
        check_int(*args)


def test_check_int_accepts_numpy_and_returns_int() -> None:
    v = check_int("n", np.int32(4), 1, 10)
    assert v == 4 and type(v) is int


def test_check_number_bounds() -> None:
    assert check_number("p", 1.0, 0.0, 1.0) == 1.0
    with pytest.raises(ValueError, match=r"p: expected a number in \(0.0, 1.0\], got 0.0"):
        check_number("p", 0.0, 0.0, 1.0, low_open=True)
    with pytest.raises(ValueError, match="x: expected a finite number, got inf"):
        check_number("x", math.inf)
    with pytest.raises(ValueError, match="x: expected a finite number, got True"):
        check_number("x", True)


def test_give_back_freed_memory_lowers_the_resident_size() -> None:
    """Memory freed inside the C heap (blocks below glibc's mmap threshold, between
    live ones, so the heap's top cannot shrink) stays resident until it is given
    back."""
    import ctypes

    from faultbed.memory import give_back_freed_memory

    if not hasattr(ctypes.CDLL(None), "malloc_trim"):
        pytest.skip("not glibc: nothing to give back this way")

    def rss_mb() -> float:
        with open("/proc/self/status") as f:
            return next(int(line.split()[1]) / 1024 for line in f if line.startswith("RssAnon"))

    blocks = [np.ones(12_000) for _ in range(2_000)]  # 96 KB each, 190 MB in the heap
    keep = blocks[::10]  # noqa: F841  (live blocks between the freed ones)
    del blocks
    before = rss_mb()
    give_back_freed_memory()
    assert rss_mb() < before - 50
