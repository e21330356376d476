"""The pretraining corpus: simulated nominal missions of varied terrain and seeds.

Mission seeds start at :data:`CORPUS_SEED` (9,000,000), a range disjoint from every
evaluation split of a run config (1e6 train, 2e6 calibration, 3e6 validation, 4e6
test, each plus multiples of 1000 for multi-mission scenarios). Each mission is the
library's ``nominal`` scenario (its payload and battery drawn per seed from the
mission's ranges, its route, hills, bumps and friction patches drawn from the seed)
with the terrain and surroundings varied further, from the mission seed: hill slope,
a constant grade, number of bumps, friction patches, pedestrian rate and ambient
temperature (:func:`corpus_variation`).

Examples
--------
>>> corpus_variation(9_000_000) == corpus_variation(9_000_000)
True
>>> 0.0 <= corpus_variation(9_000_001)["terrain_slope_deg"] <= 8.0
True
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

CORPUS_SEED = 9_000_000
SCENARIO = "nominal"


def corpus_variation(seed: int) -> dict[str, Any]:
    """Mission-spec fields drawn from ``seed`` (the same seed, the same fields)."""
    rng = np.random.default_rng([int(seed), 0xC0A9])
    return {
        "terrain_slope_deg": round(float(rng.uniform(0.0, 8.0)), 3),
        "terrain_grade_deg": round(float(rng.uniform(-3.0, 3.0)), 3),
        "terrain_bumps": int(rng.integers(0, 150)),
        "terrain_friction_patches": int(rng.integers(0, 13)),
        "pedestrian_rate_per_min": round(float(rng.uniform(0.0, 2.5)), 3),
        "ambient_temp_c": round(float(rng.uniform(0.0, 35.0)), 2),
    }


def build_corpus(
    n_missions: int,
    *,
    first_seed: int = CORPUS_SEED,
    duration_s: float = 180.0,
    progress: bool = False,
) -> tuple[list[np.ndarray], tuple[str, ...], list[dict[str, Any]]]:
    """Simulate ``n_missions`` nominal missions with seeds ``first_seed + i``.

    Returns
    -------
    (series, channels, missions)
        The (T, C) arrays, their channel names and, per mission, its seed, varied
        fields and drawn payload/battery (from the recording's metadata).
    """
    from faultbed.scenarios.schema import load_scenario

    if isinstance(n_missions, bool) or not isinstance(n_missions, int) or n_missions < 2:
        raise ValueError(f"corpus: need at least 2 missions, got {n_missions!r}")
    base = load_scenario(SCENARIO).with_duration(float(duration_s))
    mission = base.get()
    series: list[np.ndarray] = []
    channels: tuple[str, ...] | None = None
    missions: list[dict[str, Any]] = []
    from tqdm.autonotebook import tqdm

    for i in tqdm(range(n_missions), desc="corpus", disable=not progress, leave=False):
        seed = int(first_seed) + i
        fields = corpus_variation(seed)
        spec = dataclasses.replace(mission.spec, **fields)
        spec.validate(f"corpus mission {seed}")
        scen = dataclasses.replace(base, missions=(dataclasses.replace(mission, spec=spec),))
        rec = scen.simulate(seed)
        if channels is None:
            channels = tuple(rec.channels)
        elif tuple(rec.channels) != channels:
            raise ValueError(f"corpus mission {seed}: channels differ from the first mission")
        series.append(np.asarray(rec.data, dtype=np.float64))
        start = rec.meta.get("start", {})
        drawn = {
            "payload_kg": round(float(start.get("payload_kg", float("nan"))), 3),
            "battery_soc": round(float(start.get("battery_soc", float("nan"))), 4),
        }
        missions.append({"seed": seed, **fields, **drawn})
    assert channels is not None
    return series, channels, missions
