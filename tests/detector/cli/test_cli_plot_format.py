"""``faultbed plot --out``: the file holds the format its suffix names."""

from __future__ import annotations

import pytest

from tests.cli_helpers import run_cli
from tests.detector.cli.test_cli_inspect_plot import recording  # noqa: F401 (fixture)

MAGIC = {".png": b"\x89PNG\r\n\x1a\n", ".pdf": b"%PDF-", ".svg": b"<?xml"}


@pytest.mark.exact
@pytest.mark.parametrize("suffix", [".png", ".pdf", ".svg", ".PDF"])
def test_the_suffix_picks_the_format(recording, tmp_path, capsys, suffix) -> None:  # noqa: F811
    out = tmp_path / f"fig{suffix}"
    code, _, err = run_cli(capsys, "plot", "-q", "--channels", "battery.*", "--out", str(out),
                            str(recording))  # fmt: skip
    assert code == 0, err
    data = out.read_bytes()
    assert data.startswith(MAGIC[suffix.lower()])
    if suffix.lower() == ".svg":
        assert b"<svg" in data[:2000]
    assert [p.name for p in tmp_path.iterdir()] == [out.name]  # no temp file left


@pytest.mark.parametrize("name", ["fig.jpeg", "fig.txt", "fig"])
def test_an_unknown_suffix_is_refused_before_anything(recording, tmp_path, capsys, name):  # noqa: F811
    out = tmp_path / name
    code, _, err = run_cli(capsys, "plot", "--out", str(out), str(recording))
    assert code == 2 and err.count("\n") == 1
    assert f"{out}: unknown figure format" in err and ".png, .pdf, .svg" in err
    assert list(tmp_path.iterdir()) == []
