"""``faultbed inspect`` and ``faultbed plot`` on a real recording and on bad files."""

from __future__ import annotations

import pytest
from faultbed.scenarios.mission import MissionSpec, simulate

from tests.cli_helpers import run_cli


class Window:
    name, kind = "drain-1", "power_drain"

    def intensity(self, t):
        return 1.0 if 3.0 <= t < 5.0 else 0.0

    def apply(self, effects, level):
        effects.parasitic_conductance = 0.3

    def window(self):
        return {
            "name": self.name,
            "kind": self.kind,
            "start": 3.0,
            "end": 5.0,
            "profile": "abrupt",
            "conductance": 0.3,
        }


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    rec = simulate(MissionSpec(duration_s=8.0), 3, faults=[Window()], scenario={"name": "cli"})
    return rec.write(tmp_path_factory.mktemp("rec") / "m.parquet")


def test_inspect_prints_metadata_channels_and_faults(recording, capsys):
    code, out, _ = run_cli(capsys, "inspect", str(recording))
    assert code == 0
    assert "seed 3" in out and "scenario   cli" in out
    assert "samples    400 at 50 Hz" in out
    lines = out.splitlines()
    head = lines.index("fault windows (1)")
    header, row = lines[head + 1].split(), lines[head + 2].split()
    assert header == ["name", "kind", "start", "s", "end", "s", "profile", "target", "parameters"]
    assert row == ["drain-1", "power_drain", "3", "5", "abrupt", "-", "conductance=0.3"]
    # A clean table: no JSON or TOML punctuation left over.
    assert not any(ch in lines[head + 2] for ch in '{}"')
    line = next(x for x in out.splitlines() if x.strip().startswith("battery.voltage"))
    assert " V " in line and "battery terminal voltage" in line
    assert "labelled   100 samples faulty" in out


def test_fault_table_columns_line_up_and_show_vectors():
    from faultbed.detector.cli.inspect import fault_table

    rows = fault_table(
        [
            {
                "name": "a",
                "kind": "gnss_multipath",
                "start": 1.5,
                "end": 10.0,
                "profile": "abrupt",
                "target": None,
                "parameters": {"offset_m": [4.0, -2.0, 0.0]},
            },
            {
                "name": "long-name",
                "kind": "tyre",
                "start": 100.0,
                "end": 120.25,
                "profile": {"kind": "ramp"},
                "target": "rl",
                "parameters": {},
            },
        ]
    )
    assert len(rows) == 3 and len({r.index("profile") for r in rows[:1]}) == 1
    # Every row's "end" column ends at the same place as the header's.
    end = rows[0].index("end s") + len("end s")
    assert rows[1][end - 2 : end] == "10" and rows[2][end - 6 : end] == "120.25"
    assert "offset_m=[4, -2, 0]" in rows[1] and rows[1].rstrip().endswith("]")
    assert rows[2].split()[4:] == ["ramp", "rl", "-"]


def test_inspect_json_is_the_metadata(recording, capsys):
    import json

    code, out, _ = run_cli(capsys, "inspect", "--json", str(recording))
    assert code == 0
    assert json.loads(out)["faults"][0]["name"] == "drain-1"


def test_inspect_and_plot_refuse_foreign_files(tmp_path, capsys):
    bad = tmp_path / "notes.parquet"
    bad.write_text("hello")
    for verb in ("inspect", "plot"):
        code, _, err = run_cli(capsys, verb, str(bad))
        assert code == 2
        assert err.startswith("faultbed: error:") and "notes.parquet" in err
        assert len(err.strip().splitlines()) == 1
    code, _, err = run_cli(capsys, "inspect", str(tmp_path / "absent.parquet"))
    assert code == 2 and "absent.parquet" in err


def test_malformed_metadata_and_labels_exit_2_with_one_line(recording, tmp_path, capsys):
    import json

    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pq.read_table(recording)
    meta = json.loads(table.schema.metadata[b"faultbed"])
    cases = {
        "rate.parquet": ({**meta, "sample_rate_hz": None}, None, "'sample_rate_hz'"),
        "faults.parquet": ({**meta, "faults": [1, 2]}, None, "'faults[0]'"),
        "label.parquet": (meta, 7, "column 'label': row 0 holds 7"),
    }
    for name, (doc, label0, expected) in cases.items():
        t = table
        if label0 is not None:
            lab = t.column("label").to_numpy().copy()
            lab[0] = label0
            t = t.set_column(t.schema.get_field_index("label"), "label", pa.array(lab))
        t = t.replace_schema_metadata({b"faultbed": json.dumps(doc).encode()})
        pq.write_table(t, tmp_path / name)
        for verb in ("inspect", "plot"):
            code, _, err = run_cli(capsys, verb, str(tmp_path / name))
            assert code == 2, (verb, name)
            assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
            assert name in err and expected in err, err


@pytest.mark.exact
def test_plot_writes_a_png_beside_the_file(recording, capsys):
    code, out, _ = run_cli(capsys, "plot", "--quiet", str(recording))
    png = recording.with_suffix(".png")
    assert code == 0 and out.strip() == str(png)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000


@pytest.mark.exact
def test_plot_channel_globs_and_out(recording, tmp_path, capsys):
    out_png = tmp_path / "few.png"
    code, _, _ = run_cli(
        capsys,
        "plot",
        "-q",
        "--channels",
        "battery.*,wheel.fl.*",
        "--out",
        str(out_png),
        str(recording),
    )
    assert code == 0 and out_png.read_bytes()[:4] == b"\x89PNG"
    code, _, err = run_cli(capsys, "plot", "--channels", "lidar.*", str(recording))
    assert code == 2 and "lidar.*" in err
    code, _, err = run_cli(capsys, "plot", "--out", str(tmp_path / "no" / "x.png"), str(recording))
    assert code == 2 and "x.png" in err


def test_fault_spans_and_groups():
    import numpy as np
    from faultbed.detector.plotting import channel_groups, fault_spans

    assert fault_spans(np.zeros(4), np.arange(4) * 0.02, 0.02) == []
    groups = channel_groups(["gnss.east", "gnss.north", "gnss.fix", "gnss.sats", "gnss.cn0"])
    assert groups["gnss position"] == ["gnss.east", "gnss.north"]
    assert groups["gnss fix, sats"] == ["gnss.fix", "gnss.sats"]


def test_plot_draws_a_finite_extreme_sample_and_says_so(recording, tmp_path, capsys):
    """A finite 1e308 (the format accepts it) overflowed matplotlib's tick formatter."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pq.read_table(recording)
    i = table.schema.get_field_index("imu.accel.x")
    x = table.column(i).to_numpy().copy()
    x[100], x[200] = 1e308, -3e200
    big = tmp_path / "big.parquet"
    pq.write_table(table.set_column(i, "imu.accel.x", pa.array(x)), big)
    out_png = tmp_path / "big.png"
    code, out, err = run_cli(capsys, "plot", "-q", "--out", str(out_png), str(big))
    assert code == 0 and out.strip() == str(out_png), err
    assert out_png.read_bytes()[:4] == b"\x89PNG"
    assert err.strip() == (
        "faultbed plot: imu.accel.x: 2 samples beyond ±1e+100 (largest 1e+308), "
        "drawn as markers at the panel edge"
    )
    # the markers sit on the panel's edges, which the other samples set
    import matplotlib.pyplot as plt
    from faultbed.detector.plotting import build_figure
    from faultbed.scenarios.recording import Recording

    fig = build_figure(Recording.read(big), channels="imu.accel.*")
    try:
        (ax,) = [a for a in fig.axes if a.get_label() == "panel:imu accel"]
        lo, hi = ax.get_ylim()
        assert -1e3 < lo < hi < 1e3
        edges = [ln.get_ydata()[0] for ln in ax.lines if ln.get_marker() in ("^", "v")]
        assert sorted(edges) == [lo, hi]
        assert any("1e+308 (off scale)" in t.get_text() for t in ax.texts)
    finally:
        plt.close(fig)


@pytest.mark.parametrize("patterns", [",", " , ,", ""])
def test_plot_refuses_an_empty_pattern_list(recording, capsys, patterns):
    code, _, err = run_cli(capsys, "plot", "--channels", patterns, str(recording))
    assert code == 2 and err.count("\n") == 1, err
    assert "--channels: the pattern list" in err and "is empty" in err
