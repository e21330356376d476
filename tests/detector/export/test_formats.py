"""``faultbed export format NAME|module:Class``: the export format registry."""

from __future__ import annotations

import json

import numpy as np
import pytest
from faultbed.detector.export.formats import (
    FORMATS,
    RecordingFormat,
    export_format,
    format_names,
    register_format,
)
from faultbed.scenarios.mission import MissionSpec, simulate
from faultbed.scenarios.recording import Recording

from tests.cli_helpers import DrainWindow, run_cli


class JsonSummary(RecordingFormat):
    """Per recording, its length and the mean of each channel (what a user might write)."""

    suffix = ".summary.json"

    def write_one(self, recording, path):
        means = {c: float(np.nanmean(recording.channel(c))) for c in recording.channels[:3]}
        path.write_text(json.dumps({"n": recording.n_samples, "means": means}))


class Failing(RecordingFormat):
    """Writes half a file, then fails: nothing may be left behind."""

    suffix = ".bin"

    def write_one(self, recording, path):
        path.write_bytes(b"half")
        raise OSError("disk full")


class NoWriter(RecordingFormat):
    suffix = ".x"


@pytest.fixture(scope="module")
def recs(tmp_path_factory):
    d = tmp_path_factory.mktemp("fmt")
    faults = [DrainWindow("drain", 1.0, 2.0)]
    paths = []
    for seed in (3, 4):
        rec = simulate(MissionSpec(duration_s=3.0), seed, faults=faults, scenario={"name": "f"})
        paths.append(rec.write(d / f"m-{seed}.parquet"))
    return paths


def test_the_built_in_formats_are_registered_and_write_what_their_sub_commands_write(
    recs, tmp_path, capsys
):
    assert {"rosbag", "csv", "tsb_ad"} <= set(format_names())
    for sub, name in (("csv", "csv"), ("tsb-ad", "tsb_ad")):
        a, b = tmp_path / f"{sub}-sub", tmp_path / f"{sub}-fmt"
        assert run_cli(capsys, "export", sub, "-q", *map(str, recs), "--out", str(a))[0] == 0
        code, out, _ = run_cli(
            capsys, "export", "format", name, "-q", *map(str, recs), "--out", str(b)
        )
        assert code == 0
        files = sorted(p.name for p in a.iterdir())
        assert files == sorted(p.name for p in b.iterdir()) and len(files) >= 2
        for f in files:
            assert (a / f).read_bytes() == (b / f).read_bytes(), f
        assert len(out.split()) == len(recs)  # each output printed as it is written


def test_a_class_of_ones_own_by_module_path(recs, tmp_path, capsys):
    spec = f"{__name__}:JsonSummary"
    code, out, _ = run_cli(
        capsys, "export", "format", spec, "-q", *map(str, recs), "--out", str(tmp_path)
    )
    assert code == 0
    for p in recs:
        got = json.loads((tmp_path / f"{p.stem}.summary.json").read_text())
        rec = Recording.read(p)
        assert got["n"] == rec.n_samples
        c = rec.channels[0]
        assert got["means"][c] == pytest.approx(float(np.nanmean(rec.channel(c))))
    assert sorted(out.split()) == sorted(str(tmp_path / f"{p.stem}.summary.json") for p in recs)
    # an output already there is refused without --force, and replaced with it
    code, _, err = run_cli(capsys, "export", "format", spec, str(recs[0]), "--out", str(tmp_path))
    assert code == 2 and "--force" in err and len(err.strip().splitlines()) == 1, err
    code, _, _ = run_cli(
        capsys, "export", "format", spec, "-q", "--force", str(recs[0]), "--out", str(tmp_path)
    )
    assert code == 0


def test_a_registered_format_and_the_bad_ones_in_one_line(recs, tmp_path, capsys):
    register_format("json_summary", JsonSummary)
    try:
        assert export_format("json_summary").name == "json_summary"
        fmt = export_format("json_summary")
        written = fmt.export([recs[0]], tmp_path / "reg")
        assert [p.name for p in written] == [f"{recs[0].stem}.summary.json"]
    finally:
        FORMATS.entries.pop("json_summary", None)
    for spec, needle in (
        ("nope", "unknown export format 'nope' (expected one of rosbag, csv, tsb_ad"),
        (f"{__name__}:NoWriter", "NoWriter lacks write_one"),
        ("no_such_module:Fmt", "cannot import no_such_module:Fmt"),
    ):
        code, _, err = run_cli(
            capsys, "export", "format", spec, str(recs[0]), "--out", str(tmp_path)
        )
        assert code == 2 and needle in err and len(err.strip().splitlines()) == 1, (spec, err)


def test_a_failing_writer_leaves_no_file_and_the_earlier_outputs_whole(recs, tmp_path, capsys):
    out = tmp_path / "out"
    code, _, err = run_cli(
        capsys, "export", "format", f"{__name__}:Failing", *map(str, recs), "--out", str(out)
    )
    assert code != 0 and "disk full" in err
    assert sorted(p.name for p in out.iterdir()) == []  # no half-written .bin, no temporary


@pytest.mark.parametrize("name", format_names())
def test_every_registered_format_keeps_the_contract(name, tmp_path):
    from faultbed.detector.export.formats import check_export_format

    check_export_format(FORMATS.get(name), tmp_path)


def test_the_contract_check_catches_a_format_that_overwrites_or_leaves_litter(tmp_path):
    from faultbed.detector.export.formats import check_export_format

    check_export_format(JsonSummary, tmp_path / "ok")

    class Overwrites:
        def export(self, files, out, **kw):
            out.mkdir(parents=True, exist_ok=True)
            paths = [out / f"{f.stem}.txt" for f in files]
            for p in paths:
                p.write_text("again")  # no check that it was there
            return paths

    with pytest.raises(AssertionError, match="must be refused without force"):
        check_export_format(Overwrites, tmp_path / "over")

    class Litter(JsonSummary):
        def write_one(self, recording, path):
            super().write_one(recording, path)
            (path.parent / ".scratch").write_text("x")

    with pytest.raises(AssertionError, match=r"left files it did not return: \['.scratch'\]"):
        check_export_format(Litter, tmp_path / "litter")
