"""Delivery routes drawn from the seed: a chain of legs from the start point.

Each leg has a random length and turns by a random angle from the previous heading;
a leg that would leave the terrain (with a margin) is redrawn, then pointed back
toward the centre. The number of draws per leg is fixed, so a route's legs do not
depend on how many redraws an earlier leg needed.
"""

from __future__ import annotations

import math

import numpy as np

# Share of the mission the robot is expected to spend driving at cruise speed; the
# rest goes to turns, slowing at waypoints and pedestrian stops.
DRIVING_SHARE = 0.82
MARGIN_M = 8.0
TRIES = 16


def route_length_target(duration_s: float, cruise_speed: float) -> float:
    """Route length (m) a mission of ``duration_s`` can drive with time to spare.

    Examples
    --------
    >>> route_length_target(100.0, 1.0)
    82.0
    """
    return DRIVING_SHARE * duration_s * cruise_speed


def generate_route(
    rng: np.random.Generator,
    duration_s: float,
    cruise_speed: float,
    leg_m: tuple[float, float] | list[float],
    turn_deg: float,
    terrain_size_m: float,
    legs: int | None = None,
) -> tuple[list[list[float]], float]:
    """Waypoints ``[[east, north], ...]`` and the start heading (rad).

    Examples
    --------
    >>> import numpy as np
    >>> wps, yaw = generate_route(np.random.default_rng(0), 60.0, 1.2, (8, 20), 90, 100)
    >>> len(wps) >= 1 and all(abs(c) < 50 for p in wps for c in p)
    True
    """
    lo, hi = float(leg_m[0]), float(leg_m[1])
    half = terrain_size_m / 2.0 - MARGIN_M
    # One fixed block of draws: heading, then per leg TRIES (length, turn) pairs.
    start_yaw = float(rng.uniform(-math.pi, math.pi))
    if legs is None:
        target = route_length_target(duration_s, cruise_speed)
        # The first leg may be shorter so short missions still reach a waypoint.
        legs = max(1, math.ceil(target / (0.5 * (lo + hi))))
    else:
        target = math.inf
    draws = rng.uniform(size=(legs, TRIES, 2))
    pts: list[list[float]] = []
    x = y = 0.0
    heading = start_yaw
    travelled = 0.0
    turn = math.radians(turn_deg)
    for i in range(legs):
        for j in range(TRIES + 1):
            if j == TRIES:  # no draw fits: head back toward the centre
                length = lo
                h = math.atan2(-y, -x) if (x or y) else heading
            else:
                length = lo + (hi - lo) * draws[i, j, 0]
                h = heading if i == 0 else heading + turn * (2.0 * draws[i, j, 1] - 1.0)
            length = min(length, max(target - travelled, 0.5 * lo))
            nx, ny = x + length * math.cos(h), y + length * math.sin(h)
            if abs(nx) <= half and abs(ny) <= half:
                break
        x, y, heading = nx, ny, h
        travelled += length
        pts.append([round(float(x), 3), round(float(y), 3)])
        if travelled >= target:
            break
    return pts, start_yaw
