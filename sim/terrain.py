"""Terrain of a public place: smooth hills, small bumps, patches of low friction.

The height map becomes a MuJoCo heightfield (rows along y, columns along x, both from
``-size/2``); the friction map is looked up under each wheel at every 50 Hz sample
and written into that wheel's contact friction (wheels have contact priority over
the ground, so their friction is the contact's friction).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

HEIGHT_CELL_M = 0.2
FRICTION_CELL_M = 0.5


@dataclass(frozen=True)
class TerrainParams:
    """Plain parameters of a terrain (see ``faultbed.scenarios.mission.MissionSpec``)."""

    size_m: float = 120.0
    slope_deg: float = 4.0
    bumps: int = 60
    bump_height_m: float = 0.03
    friction_patches: int = 6
    friction_range: tuple[float, float] = (0.45, 0.75)
    base_friction: float = 0.95
    grade_deg: float = 0.0  # a constant grade rising toward east (+x), on top


class Terrain:
    """A generated terrain: height grid, friction grid and lookups.

    Heights are shifted so that the ground at the start point (0, 0) is at z = 0.

    Examples
    --------
    >>> import numpy as np
    >>> t = Terrain.generate(TerrainParams(size_m=40, slope_deg=0, bumps=0,
    ...                                    friction_patches=0), np.random.default_rng(0))
    >>> float(t.height(3.0, -2.0)), float(t.friction(1.0, 1.0))
    (0.0, 0.95)
    """

    def __init__(self, params: TerrainParams, heights: np.ndarray, friction: np.ndarray):
        self.params = params
        self.heights = heights
        self.friction_grid = friction
        self.half = params.size_m / 2.0
        self._fn = friction.shape[0]
        self._hn = heights.shape[0]
        # Plain Python lists for fast scalar lookups in the 50 Hz loop.
        self._frows = friction.tolist()
        self._hflat = heights.ravel().tolist()

    @classmethod
    def generate(cls, params: TerrainParams, rng: np.random.Generator) -> Terrain:
        """Draw hills, bumps and friction patches from ``rng`` (a fixed number of draws
        per feature, so one feature's count does not shift another's)."""
        half = params.size_m / 2.0
        n = round(params.size_m / HEIGHT_CELL_M) + 1
        axis = np.linspace(-half, half, n)
        x, y = np.meshgrid(axis, axis)  # row index = y, column index = x
        hills_rng, bumps_rng, patch_rng = rng.spawn(3)

        heights = np.zeros((n, n))
        if params.slope_deg > 0:
            for _ in range(10):
                cx, cy = hills_rng.uniform(-half, half, 2)
                sigma = hills_rng.uniform(8.0, 25.0)
                amp = hills_rng.normal()
                heights += amp * np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2 * sigma**2))
            gy, gx = np.gradient(heights, HEIGHT_CELL_M)
            steepest = float(np.max(np.hypot(gx, gy)))
            if steepest > 0:
                heights *= math.tan(math.radians(params.slope_deg)) / steepest

        if params.bumps > 0 and params.bump_height_m > 0:
            draws = bumps_rng.uniform(size=(params.bumps, 4))
            for ux, uy, us, uh in draws:
                cx, cy = (2 * ux - 1) * (half - 2), (2 * uy - 1) * (half - 2)
                sigma = 0.25 + 0.35 * us
                h = params.bump_height_m * (0.3 + 0.7 * uh)
                # Evaluate each bump only on its own neighbourhood.
                c0 = max(0, int((cx - 4 * sigma + half) / HEIGHT_CELL_M))
                c1 = min(n, int((cx + 4 * sigma + half) / HEIGHT_CELL_M) + 2)
                r0 = max(0, int((cy - 4 * sigma + half) / HEIGHT_CELL_M))
                r1 = min(n, int((cy + 4 * sigma + half) / HEIGHT_CELL_M) + 2)
                xs, ys = x[r0:r1, c0:c1], y[r0:r1, c0:c1]
                heights[r0:r1, c0:c1] += h * np.exp(
                    -((xs - cx) ** 2 + (ys - cy) ** 2) / (2 * sigma**2)
                )

        if params.grade_deg:
            heights += x * math.tan(math.radians(params.grade_deg))
        heights -= _bilinear(heights, 0.0, 0.0, half, HEIGHT_CELL_M)

        nf = round(params.size_m / FRICTION_CELL_M) + 1
        faxis = np.linspace(-half, half, nf)
        fx, fy = np.meshgrid(faxis, faxis)
        friction = np.full((nf, nf), float(params.base_friction))
        lo, hi = params.friction_range
        for ux, uy, ur, um in patch_rng.uniform(size=(params.friction_patches, 4)):
            cx, cy = (2 * ux - 1) * half, (2 * uy - 1) * half
            radius = 2.0 + 6.0 * ur
            inside = (fx - cx) ** 2 + (fy - cy) ** 2 <= radius**2
            friction[inside] = lo + (hi - lo) * um
        return cls(params, heights, friction)

    def height(self, x: float, y: float) -> float:
        """Ground height (m) at world (x, y), bilinear like MuJoCo's heightfield."""
        return _bilinear(self.heights, x, y, self.half, HEIGHT_CELL_M)

    def contact_plane(self, x: float, y: float) -> tuple[float, float, float, float]:
        """Height and unit normal ``(h, nx, ny, nz)`` of the ground under (x, y).

        The plane of the bilinear patch at (x, y): height and slopes from the four
        corner heights of the grid cell.

        Examples
        --------
        >>> import numpy as np
        >>> p = TerrainParams(size_m=20, slope_deg=0, bumps=0, friction_patches=0,
        ...                   grade_deg=45.0)
        >>> t = Terrain.generate(p, np.random.default_rng(0))
        >>> [round(v, 4) + 0.0 for v in t.contact_plane(2.0, 1.0)]
        [2.0, -0.7071, 0.0, 0.7071]
        """
        g = self._hflat
        n = self._hn
        fx = (x + self.half) / HEIGHT_CELL_M
        fy = (y + self.half) / HEIGHT_CELL_M
        lim = n - 1.000001
        fx = 0.0 if fx < 0.0 else (lim if fx > lim else fx)
        fy = 0.0 if fy < 0.0 else (lim if fy > lim else fy)
        c, r = int(fx), int(fy)
        ax, ay = fx - c, fy - r
        i = r * n + c
        h00, h01 = g[i], g[i + 1]
        h10, h11 = g[i + n], g[i + n + 1]
        lo = h00 + ax * (h01 - h00)
        hi = h10 + ax * (h11 - h10)
        h = lo + ay * (hi - lo)
        hx = ((1.0 - ay) * (h01 - h00) + ay * (h11 - h10)) / HEIGHT_CELL_M
        hy = (hi - lo) / HEIGHT_CELL_M
        inv = 1.0 / math.sqrt(1.0 + hx * hx + hy * hy)
        return h, -hx * inv, -hy * inv, inv

    def friction(self, x: float, y: float) -> float:
        """Friction coefficient of the ground cell under (x, y); edges extend outward."""
        n = self._fn
        c = int((x + self.half) / FRICTION_CELL_M + 0.5)
        r = int((y + self.half) / FRICTION_CELL_M + 0.5)
        c = 0 if c < 0 else (n - 1 if c >= n else c)
        r = 0 if r < 0 else (n - 1 if r >= n else r)
        return self._frows[r][c]

    def slope_at(self, x: float, y: float) -> float:
        """Terrain grade (rad) at (x, y), from central differences."""
        d = HEIGHT_CELL_M
        gx = (self.height(x + d, y) - self.height(x - d, y)) / (2 * d)
        gy = (self.height(x, y + d) - self.height(x, y - d)) / (2 * d)
        return math.atan(math.hypot(gx, gy))

    def hfield(self) -> tuple[np.ndarray, float, float]:
        """``(data in [0, 1] row-major, elevation range, base z)`` for MuJoCo."""
        lo, hi = float(self.heights.min()), float(self.heights.max())
        span = max(hi - lo, 1e-3)
        data = (self.heights - lo) / span
        return data.ravel(), span, lo


def _bilinear(grid: np.ndarray, x: float, y: float, half: float, cell: float) -> float:
    n = grid.shape[0]
    fx = min(max((x + half) / cell, 0.0), n - 1.000001)
    fy = min(max((y + half) / cell, 0.0), n - 1.000001)
    c, r = int(fx), int(fy)
    ax, ay = fx - c, fy - r
    return float(
        (1 - ay) * ((1 - ax) * grid[r, c] + ax * grid[r, c + 1])
        + ay * ((1 - ax) * grid[r + 1, c] + ax * grid[r + 1, c + 1])
    )
