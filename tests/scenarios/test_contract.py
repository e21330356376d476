"""The contract every registered scenario keeps (as dm_control's suite_test does).

For every built-in scenario, shortened so that the suite stays fast (the windows
rescale with the mission), and every mission of it:

- deterministic: the same seed gives the same bytes, labels and metadata;
- finite channels, except the documented GNSS gaps (NaN only where there is no fix);
- labels equal to the fault windows, to the sample, from an independent exact
  computation; the ``fault`` column names exactly the active faults;
- the fault-free twin is identical to the byte before the first fault, and the fault
  has a consequence after it.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
from faultbed.scenarios.schema import list_scenarios, load_scenario
from faultbed.sim.channels import CHANNELS

DURATION_S = 24.0  # every mission, shortened; lifelong keeps its 8 faults in order
SEED = 11


def expected_labels(windows: list[dict], n: int) -> tuple[np.ndarray, list[str]]:
    """Labels and fault column from the metadata windows, in exact rational time."""
    label = np.zeros(n, dtype=np.int8)
    names = [[] for _ in range(n)]
    for w in windows:
        s = Fraction(repr(w["start"]))
        e = Fraction(repr(w["end"]))
        p = w["parameters"]
        k_lo = max(0, int(np.floor(s * 50)) - 1)
        k_hi = min(n, int(np.ceil(e * 50)) + 1)
        for k in range(k_lo, k_hi):
            t = Fraction(k, 50)
            if not (s <= t < e):
                continue
            if w["profile"] == "ramp" and t == s:
                continue  # a ramp is 0 at its start
            if w["profile"] == "intermittent":
                period = Fraction(repr(p["period_s"]))
                if (t - s) % period >= Fraction(repr(p["duty"])) * period:
                    continue
            label[k] = 1
            names[k].append(w["name"])
    return label, ["+".join(x) for x in names]


def _cases():
    for name in list_scenarios():
        scen = load_scenario(name)
        seen: set[tuple[str, ...]] = set()
        for i, m in enumerate(scen.missions):
            # A stream's missions differ only by drift and placed faults: the first
            # mission of each set of kinds and both ends of the drift keep the contract
            # for the rest (tests/scenarios/test_stream.py covers the expansion).
            kinds = tuple(f.kind for f in m.faults)
            ends = i in (0, len(scen.missions) - 1)
            if "stream" in scen.raw and not ends and (not kinds or kinds in seen):
                continue
            seen.add(kinds)
            yield pytest.param(name, i, id=f"{name}-{m.name or 0}")


@pytest.fixture(scope="module")
def runs():
    cache: dict[tuple[str, int], tuple] = {}

    def get(name: str, i: int):
        if (name, i) not in cache:
            s = load_scenario(name).with_duration(DURATION_S)
            cache[(name, i)] = (s, s.simulate(SEED, i), s.twin().simulate(SEED, i))
        return cache[(name, i)]

    return get


@pytest.mark.exact
@pytest.mark.parametrize(("name", "mission"), list(_cases()))
def test_scenario_contract(runs, name, mission):
    scenario, rec, twin = runs(name, mission)
    m = scenario.missions[mission]
    n = round(DURATION_S * 50)

    # Deterministic for a seed (a fresh run, not the cached one).
    again = scenario.simulate(SEED, mission)
    assert again.data.tobytes() == rec.data.tobytes()
    assert again.label.tobytes() == rec.label.tobytes() and again.fault == rec.fault
    assert again.meta == rec.meta

    # Time base, metadata.
    assert rec.n_samples == n and rec.t[1] - rec.t[0] == pytest.approx(0.02)
    assert rec.channels == tuple(c.name for c in CHANNELS)
    assert rec.meta["seed"] == m.seed(SEED)
    assert rec.meta["scenario"]["name"] == name
    assert rec.meta["scenario"]["mission"] == m.name
    assert rec.fault_windows == [f.window() for f in m.faults]

    # Finite channels except documented GNSS gaps: NaN only without a fix.
    no_fix = rec.channel("gnss.fix") == 0
    for j, spec in enumerate(CHANNELS):
        col = rec.data[:, j]
        if spec.may_be_nan:
            assert not np.isinf(col).any(), spec.name
            assert not (np.isnan(col) & ~no_fix).any(), spec.name
        else:
            assert np.isfinite(col).all(), spec.name

    # Labels exactly where the windows say (independent rational-time computation).
    label, fault = expected_labels(rec.fault_windows, n)
    np.testing.assert_array_equal(rec.label, label)
    assert rec.fault == fault
    if m.faults:
        assert rec.label.any()

    # Twin: no label, identical to the byte until the first fault, different after.
    assert not twin.label.any() and set(twin.fault) == {""}
    assert twin.meta["faults"] == [] and twin.meta["scenario"]["twin"] is True
    assert twin.meta["seed"] == rec.meta["seed"]
    if not m.faults:
        assert twin.data.tobytes() == rec.data.tobytes()
        return
    k0 = int(np.ceil(Fraction(repr(m.first_fault_start)) * 50))
    assert k0 > 0
    assert twin.data[:k0].tobytes() == rec.data[:k0].tobytes()
    after = ~np.isclose(twin.data[k0:], rec.data[k0:], rtol=0, atol=0, equal_nan=True)
    assert after.any(), "the fault changed nothing"
