"""Atomic checkpoints and the durable answer journal."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from faultbed.detector.online import journal as journal_mod
from faultbed.detector.online.journal import AnswerJournal, load_checkpoint, save_checkpoint
from faultbed.detector.online.operators import Answer


def test_checkpoint_round_trip(tmp_path) -> None:
    rng = np.random.default_rng(0)
    arrays = {
        "P": rng.normal(size=(5, 5)),
        "flags": np.array([True, False]),
        "steps": np.arange(4, dtype=np.int64),
        "f32": rng.normal(size=3).astype(np.float32),
    }
    meta = {"step": 12, "rng": {"state": 2**100 + 7}, "name": "x"}
    save_checkpoint(tmp_path / "c.npz", arrays, meta)
    got, m = load_checkpoint(tmp_path / "c.npz")
    assert set(got) == set(arrays)
    for k, v in arrays.items():
        assert got[k].dtype == v.dtype and np.array_equal(got[k], v)
    assert m["step"] == 12 and m["rng"]["state"] == 2**100 + 7  # big ints stay exact
    assert list(tmp_path.iterdir()) == [tmp_path / "c.npz"]  # no temp file left


def test_failed_write_keeps_the_previous_checkpoint(tmp_path, monkeypatch) -> None:
    path = tmp_path / "c.npz"
    save_checkpoint(path, {"w": np.zeros(3)}, {"step": 1})

    def broken_savez(f, payload):
        f.write(b"PK\x03\x04 half a zip")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(journal_mod, "_savez", broken_savez)
    with pytest.raises(OSError, match="No space"):
        save_checkpoint(path, {"w": np.ones(3)}, {"step": 2})
    monkeypatch.undo()
    arrays, meta = load_checkpoint(path)
    assert meta["step"] == 1 and np.array_equal(arrays["w"], np.zeros(3))
    assert list(tmp_path.iterdir()) == [path]


def test_bad_checkpoints_are_refused(tmp_path) -> None:
    with pytest.raises(OSError, match="no checkpoint there"):
        load_checkpoint(tmp_path / "missing.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip at all")
    with pytest.raises(ValueError, match=r"junk\.npz: not a readable checkpoint"):
        load_checkpoint(tmp_path / "junk.npz")
    np.savez(tmp_path / "plain.npz", w=np.zeros(2))
    with pytest.raises(ValueError, match="no metadata"):
        load_checkpoint(tmp_path / "plain.npz")
    save_checkpoint(tmp_path / "v.npz", {}, {"version": 99})
    with pytest.raises(ValueError, match="checkpoint version 99"):
        load_checkpoint(tmp_path / "v.npz")
    with pytest.raises(ValueError, match="object dtype"):
        save_checkpoint(tmp_path / "o.npz", {"o": np.array([{}], dtype=object)}, {})
    with pytest.raises(OSError, match=r"c\.npz: folder .*dir does not exist"):
        save_checkpoint(tmp_path / "no" / "dir" / "c.npz", {}, {})


def test_journal_persists_and_checks_the_run(tmp_path) -> None:
    path = tmp_path / "a.sqlite"
    with AnswerJournal(path, fingerprint="abc") as j:
        j.append(Answer(3, 8, 1.0))
        j.append(Answer(1, 1, 0.0))
        with pytest.raises(ValueError, match="already has an answer for step 3"):
            j.append(Answer(3, 9, 0.0))
    with AnswerJournal(path, fingerprint="abc") as j:
        assert j.all() == [Answer(1, 1, 0.0), Answer(3, 8, 1.0)]
        assert j.lookup(3) == Answer(3, 8, 1.0) and j.lookup(2) is None
    with pytest.raises(ValueError, match="belongs to another run"):
        AnswerJournal(path, fingerprint="other")
    (tmp_path / "bad.sqlite").write_bytes(b"garbage" * 200)
    with pytest.raises(ValueError, match=r"bad\.sqlite: not a usable answer journal"):
        AnswerJournal(tmp_path / "bad.sqlite", fingerprint="x")


def test_journal_keeps_every_answer_through_a_sigkill(tmp_path) -> None:
    """A writer killed with SIGKILL loses none of the answers it reported written."""
    path = tmp_path / "a.sqlite"
    code = textwrap.dedent(
        f"""
        import sys
        from faultbed.detector.online.journal import AnswerJournal
        from faultbed.detector.online.operators import Answer
        j = AnswerJournal({str(path)!r}, fingerprint="k")
        k = 0
        while True:
            j.append(Answer(k, k + 2, float(k % 2)))
            print(k, flush=True)
            k += 1
        """
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, cwd=os.getcwd()
    )
    written = []
    for line in proc.stdout:
        written.append(int(line))
        if len(written) >= 40:
            break
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    proc.stdout.close()
    with AnswerJournal(path, fingerprint="k") as j:
        got = j.all()
    assert len(got) >= len(written)  # it may have committed one more before the kill
    assert [a.query_step for a in got[: len(written)]] == written
    assert all(a == Answer(a.query_step, a.query_step + 2, float(a.query_step % 2)) for a in got)


def test_checkpoint_members_are_the_bytes_of_np_savez(tmp_path) -> None:
    import io
    import zipfile

    rng = np.random.default_rng(0)
    arrays = {
        "P": rng.random((64, 64)),
        "ints": np.arange(5, dtype=np.int64),
        "flags": np.array([True, False]),
        "empty": np.zeros((0, 3)),
        "fortran": np.asfortranarray(rng.random((4, 3))),
        "strided": rng.random((6, 6))[::2],
        "scalar": np.array(2.5),
    }
    save_checkpoint(tmp_path / "c.npz", arrays, {"step": 3})
    ours = zipfile.ZipFile(tmp_path / "c.npz")
    ref_file = io.BytesIO()
    np.savez(ref_file, **arrays, __meta__=np.array("x"))
    ref = zipfile.ZipFile(ref_file)
    for name in arrays:  # the same member, byte for byte (the zip's timestamps aside)
        assert ours.read(name + ".npy") == ref.read(name + ".npy"), name
    back, meta = load_checkpoint(tmp_path / "c.npz")
    assert meta["step"] == 3
    for name, a in arrays.items():
        assert back[name].dtype == a.dtype and np.array_equal(back[name], a), name


@pytest.mark.exact
def test_a_checkpoint_of_views_is_the_file_of_the_copies(tmp_path) -> None:
    """save_checkpoint writes a SymmetricRows view block by block: the same bytes as
    the full array it stands for, and it loads back as that array."""
    from faultbed.models.rls import RLSHead

    rng = np.random.default_rng(0)
    head = RLSHead.from_prior(300, lam=0.99)
    for _ in range(5):
        head.update(rng.normal(size=300), 1.0)
    save_checkpoint(tmp_path / "a.npz", head.to_arrays(copy=False), {"step": 1})
    save_checkpoint(tmp_path / "b.npz", head.to_arrays(copy=True), {"step": 1})
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()
    arrays, meta = load_checkpoint(tmp_path / "a.npz")
    np.testing.assert_array_equal(arrays["rls.P"], head.P)
    assert meta["step"] == 1
