"""GNSS over a mission: a constellation that moves, HDOP NaN without a fix, seeded."""

from __future__ import annotations

import numpy as np
import pytest
from faultbed.scenarios.mission import MissionSpec, simulate
from faultbed.sim.channels import CHANNEL_INDEX
from faultbed.sim.effects import Effects
from faultbed.sim.gnss import Gnss, GnssParams
from faultbed.sim.simulator import SimConfig, SimStreams, Simulator
from faultbed.sim.terrain import TerrainParams


@pytest.fixture(scope="module")
def nominal():
    return simulate(MissionSpec(duration_s=60.0), 11)


def test_nominal_sats_and_hdop_move_over_a_mission(nominal):
    fix, sats, hdop = (nominal.channel(c) for c in ("gnss.fix", "gnss.sats", "gnss.hdop"))
    assert (fix == 3).all()
    assert np.isfinite(hdop).all() and (hdop > 0.3).all() and (hdop < 3.0).all()
    # The robot drives past obstacles and turns: the satellites it sees change.
    assert np.unique(sats).size >= 2
    assert np.unique(hdop).size >= 10
    # HDOP follows the geometry, not the count alone: at one count it still varies.
    at_mode = hdop[sats == np.bincount(sats.astype(int)).argmax()]
    assert np.ptp(at_mode) > 0.0
    assert np.isfinite(nominal.channel("gnss.cn0")).all()


@pytest.mark.exact
def test_same_seed_same_bytes_other_seed_other_sky(nominal):
    again = simulate(MissionSpec(duration_s=60.0), 11)
    assert again.data.tobytes() == nominal.data.tobytes()
    sky = Gnss(np.random.default_rng(1)).sky
    other = Gnss(np.random.default_rng(2)).sky
    assert np.array_equal(sky.directions(9.0), Gnss(np.random.default_rng(1)).sky.directions(9.0))
    assert not np.array_equal(sky.directions(9.0), other.directions(9.0))


@pytest.mark.exact
def test_hdop_and_position_are_nan_exactly_without_a_fix():
    flat = TerrainParams(size_m=60.0, slope_deg=0.0, bumps=0, friction_patches=0)
    sim = Simulator(SimConfig(terrain=flat, flat=True), SimStreams.from_seed(2))
    e = Effects()
    rows = []
    for k in range(1000):  # 0 -> 40 dB: 3-D, 2-D, then no fix
        e.gnss_cn0_suppression_db = 40.0 * k / 1000
        rows.append(sim.step(0.2, 0.0, e))
    rows = np.array(rows)
    fix = rows[:, CHANNEL_INDEX["gnss.fix"]]
    assert {0.0, 3.0} <= set(fix.tolist())
    for ch in ("gnss.hdop", "gnss.east", "gnss.north", "gnss.up", "gnss.speed", "gnss.course"):
        np.testing.assert_array_equal(np.isnan(rows[:, CHANNEL_INDEX[ch]]), fix == 0, err_msg=ch)
    hdop = rows[:, CHANNEL_INDEX["gnss.hdop"]]
    assert np.nanmax(hdop) <= GnssParams().max_hdop and not (hdop == 99.0).any()
    # Count and C/N0 stay defined (0 satellites used is a count, not a sentinel).
    assert np.isfinite(rows[:, CHANNEL_INDEX["gnss.sats"]]).all()
    assert np.isfinite(rows[:, CHANNEL_INDEX["gnss.cn0"]]).all()
    # HDOP rises as satellites are lost, before the fix goes.
    with_fix = np.flatnonzero(fix > 0)
    assert hdop[with_fix[-1]] > 2.0 * hdop[with_fix[0]]


def test_the_body_mask_follows_the_heading():
    # One sky, the robot at one spot: turning it changes which satellites the body hides.
    p = GnssParams(obstacles=0, body_mask_deg=40.0, body_mask_width_deg=120.0)
    g = Gnss(np.random.default_rng(4), p)
    u = g.sky.directions(0.0)
    seen = [g.sky.line_of_sight(u, 0.0, 0.0, yaw) for yaw in np.linspace(0, 2 * np.pi, 8)]
    assert len({tuple(s) for s in seen}) >= 4


def test_hdop_equals_the_closed_form_inverse_on_random_skies() -> None:
    from faultbed.sim.gnss import hdop_from_geometry

    rng = np.random.default_rng(5)
    for _ in range(300):
        n = int(rng.integers(5, 13))
        el = rng.uniform(np.radians(10), np.radians(90), n)
        az = rng.uniform(0, 2 * np.pi, n)
        los = np.c_[np.cos(el) * np.sin(az), np.cos(el) * np.cos(az), np.sin(el)]
        for three_d in (True, False):
            cols = 3 if three_d else 2
            g = np.c_[los[:, :cols], np.ones(n)]
            q = np.linalg.inv(g.T @ g)
            want = np.sqrt(q[0, 0] + q[1, 1])
            assert hdop_from_geometry(los, three_d) == pytest.approx(want, rel=1e-9)
    flat = np.array([[1.0, 0, 0], [0.5, 0, 0.5], [-1.0, 0, 0], [0.2, 0, 0.9]])  # one plane
    assert np.isnan(hdop_from_geometry(flat, solve_height=True))


@pytest.mark.exact
def test_a_recording_is_the_same_bytes_on_other_blas_kernels(tmp_path) -> None:
    """HDOP scales the GNSS noise: computed through BLAS, its last bit (and so every
    GNSS channel's) depended on the kernel OpenBLAS picked for the CPU."""
    import os
    import subprocess
    import sys

    args = ["generate", "-s", "gnss_jamming", "--seed", "2", "--duration", "20", "-q"]
    files = []
    for core in ("", "Prescott", "SandyBridge"):
        out = tmp_path / (core or "native")
        env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_CORETYPE"}
        env |= {"OPENBLAS_CORETYPE": core} if core else {}
        code = "from faultbed.detector.cli import main; main()"
        subprocess.run([sys.executable, "-c", code, *args, "--out", str(out)], env=env,
                       check=True, capture_output=True)  # fmt: skip
        (f,) = out.glob("*.parquet")
        files.append(f.read_bytes())
    assert files[0] == files[1] == files[2]
