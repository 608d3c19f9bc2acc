"""Procedural obstacle course: a seeded heightfield of square tiles, each with one kind of feature.

Feature kinds follow TASKS.md section 1: slopes, steps, rough ground, discrete obstacles, rocks, pits
and waves. Feature tiles alternate with lightly rough ones (a checkerboard), and each feature tile
draws a difficulty in [0, 1] that places it within its range (a 0.05 m step at 0, a 0.12 m step at
1), so every course mixes easy and hard ground. Steps, obstacles, rocks and pits stop below the
rover's 0.17 m wheel radius (TASKS.md's 0.2 m steps and 0.4 m obstacles were 1-4 radii of the old
0.1 m wheels, many impassable), and slopes stop at 0.3 (TASKS.md's 0.5 is steeper than the lowest
randomised wheel friction, 0.4, can climb), so a nominal rover can cross the course at the target
speed. Slopes and steps run across one axis of
their tile (a ridge or a trench). Every tile has a flat spawn pad at its centre and meets its
neighbours at height zero, so the course is continuous. One heightfield is shared by all worlds
(MuJoCo-Warp collides against it at a cost that does not grow with its size); worlds differ by the
pad they spawn on.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import newton
import numpy as np
import warp as wp

FEATURES = ("rough", "slope", "steps", "obstacles", "rocks", "pits", "waves")
"""Tile feature kinds."""
MARS_RED = (0.72, 0.42, 0.26)
"""Render colour of the course."""


@dataclass(frozen=True)
class TerrainConfig:
    """Size and feature ranges of the obstacle course (lengths in metres, slopes as rise / run)."""

    size: float = 96.0
    """Side length of the square course, centred on the origin."""
    resolution: float = 0.1
    """Grid spacing of the heightfield."""
    tile: float = 4.0
    """Side length of one feature tile."""
    pad_radius: float = 0.6
    """Half side of the flat spawn pad at each tile centre."""
    spawn_extent: float = 12.0
    """Spawn pads lie within +-spawn_extent of the origin: 120 s at the rover's top speed (0.267 m/s)
    stays on the course."""
    features: tuple[str, ...] = FEATURES
    """Kinds to draw feature tiles from (uniformly)."""
    feature_spacing: bool = True
    """Feature tiles on a checkerboard, with lightly rough tiles between them: a rover meets a
    feature every other tile (~2-3 per 120-s episode) rather than on every tile."""
    slope: tuple[float, float] = (0.1, 0.3)
    step_height: tuple[float, float] = (0.05, 0.12)
    step_width: tuple[float, float] = (0.4, 0.8)
    rough_height: tuple[float, float] = (0.02, 0.1)
    obstacle_height: tuple[float, float] = (0.05, 0.15)
    obstacle_size: tuple[float, float] = (0.15, 0.5)
    rock_height: tuple[float, float] = (0.05, 0.15)
    rock_radius: tuple[float, float] = (0.1, 0.35)
    pit_depth: tuple[float, float] = (0.05, 0.15)
    pit_size: tuple[float, float] = (0.3, 0.9)
    wave_amplitude: tuple[float, float] = (0.05, 0.2)
    background_rough: float = 0.02
    """Roughness added to every tile outside its pad."""
    friction: float = 0.1
    """Terrain friction. MuJoCo takes the max of the pair, so the (randomised) wheel friction rules."""

    def __post_init__(self) -> None:
        unknown = set(self.features) - set(FEATURES)
        if unknown or not self.features:
            raise ValueError(f"TerrainConfig.features must be a non-empty subset of {FEATURES}, got {self.features}")
        tiles = self.size / self.tile
        cells = self.tile / self.resolution
        if abs(tiles - round(tiles)) > 1e-6 or abs(cells - round(cells)) > 1e-6:
            raise ValueError("TerrainConfig: size must be a multiple of tile, and tile a multiple of resolution")
        if not 0.0 < self.spawn_extent < self.size / 2:
            raise ValueError(f"TerrainConfig.spawn_extent must lie in (0, size / 2), got {self.spawn_extent}")


@dataclass(frozen=True)
class Course:
    """A generated course: the height grid, its tile kinds and the spawn pads."""

    heights: np.ndarray
    """(n, n) float32 heights [m]; row index along y, column index along x, spanning +-size / 2."""
    kinds: np.ndarray
    """(tiles, tiles) index into ``FEATURES`` of each tile (row along y); -1 for a spacing tile."""
    difficulty: np.ndarray
    """(tiles, tiles) difficulty in [0, 1] of each tile: where in its ranges the tile's feature lies."""
    spawn_xyz: np.ndarray
    """(num_pads, 3) float32 centres of the spawn pads (x, y, ground height)."""
    config: TerrainConfig

    def height_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Bilinearly interpolated ground height at world (x, y)."""
        cfg = self.config
        n = self.heights.shape[0]
        u = np.clip((np.asarray(x, np.float64) + cfg.size / 2) / cfg.resolution, 0.0, n - 1.000001)
        v = np.clip((np.asarray(y, np.float64) + cfg.size / 2) / cfg.resolution, 0.0, n - 1.000001)
        c, r = np.floor(u).astype(int), np.floor(v).astype(int)
        fu, fv = u - c, v - r
        h = self.heights
        return (
            h[r, c] * (1 - fu) * (1 - fv) + h[r, c + 1] * fu * (1 - fv)
            + h[r + 1, c] * (1 - fu) * fv + h[r + 1, c + 1] * fu * fv
        )


def _tile_features(cfg: TerrainConfig, rng: np.random.Generator) -> dict[str, Callable[..., np.ndarray]]:  # noqa: C901
    """Height functions ``f(u, v, difficulty)`` of each feature kind over tile-local coordinates (u, v)
    in [-tile/2, tile/2]; ``difficulty`` in [0, 1] moves each range from its low to its high end."""
    half = cfg.tile / 2
    pad = cfg.pad_radius

    def span(bounds: tuple[float, float], d: float) -> float:
        return bounds[0] + d * (bounds[1] - bounds[0])

    def up_to(bounds: tuple[float, float], d: float) -> float:
        """A random value between the low end and the difficulty's point of the range."""
        return rng.uniform(bounds[0], span(bounds, d))

    def ridge(u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Distance inward from the two tile edges across a random axis, capped at the pad."""
        across = u if rng.random() < 0.5 else v
        return np.minimum(half - np.abs(across), half - pad)

    def outside_pad(u: np.ndarray, v: np.ndarray, width: float = 0.3) -> np.ndarray:
        """0 on the pad, rising to 1 over ``width`` beyond it."""
        return np.clip((np.maximum(np.abs(u), np.abs(v)) - pad) / width, 0.0, 1.0)

    def placed(u, v, count, draw):
        """Sum of ``count`` features placed at random away from the pad; draw(z, du, dv) -> heights."""
        z = np.zeros_like(u)
        for _ in range(count):
            while True:
                cu, cv = rng.uniform(-half + 0.3, half - 0.3, 2)
                if max(abs(cu), abs(cv)) > pad + 0.4:
                    break
            z = draw(z, u - cu, v - cv)
        return z

    def rough(u, v, d):
        amp = span(cfg.rough_height, d)
        coarse = rng.uniform(0.0, amp, (int(cfg.tile / 0.2) + 1,) * 2)
        iu = np.clip(((u + half) / 0.2).astype(int), 0, coarse.shape[0] - 1)
        iv = np.clip(((v + half) / 0.2).astype(int), 0, coarse.shape[0] - 1)
        return coarse[iv, iu] * outside_pad(u, v)

    def slope(u, v, d):
        return rng.choice((-1.0, 1.0)) * span(cfg.slope, d) * ridge(u, v)

    def steps(u, v, d):
        height, width = span(cfg.step_height, d), rng.uniform(*cfg.step_width)
        return rng.choice((-1.0, 1.0)) * height * np.floor(ridge(u, v) / width)

    def obstacles(u, v, d):
        def box(z, du, dv):
            sx, sy = rng.uniform(*cfg.obstacle_size, 2) / 2
            inside = (np.abs(du) < sx) & (np.abs(dv) < sy)
            return np.where(inside, np.maximum(z, up_to(cfg.obstacle_height, d)), z)

        return placed(u, v, 2 + round(6 * d), box)

    def rocks(u, v, d):
        def rock(z, du, dv):
            r, h = rng.uniform(*cfg.rock_radius), up_to(cfg.rock_height, d)
            return np.maximum(z, h * np.sqrt(np.clip(1.0 - (du**2 + dv**2) / r**2, 0.0, None)))

        return placed(u, v, 4 + round(10 * d), rock)

    def pits(u, v, d):
        def pit(z, du, dv):
            sx, sy = rng.uniform(*cfg.pit_size, 2) / 2
            inside = (np.abs(du) < sx) & (np.abs(dv) < sy)
            return np.where(inside, np.minimum(z, -up_to(cfg.pit_depth, d)), z)

        return placed(u, v, 1 + round(4 * d), pit)

    def waves(u, v, d):
        amp = span(cfg.wave_amplitude, d)
        ku, kv = rng.integers(1, 4, 2)
        w = np.sin(np.pi * ku * (u + half) / cfg.tile) * np.sin(np.pi * kv * (v + half) / cfg.tile)
        return amp * w * outside_pad(u, v, width=0.6)

    return {
        "rough": rough,
        "slope": slope,
        "steps": steps,
        "obstacles": obstacles,
        "rocks": rocks,
        "pits": pits,
        "waves": waves,
    }


def generate_course(cfg: TerrainConfig = TerrainConfig(), seed: int = 0) -> Course:
    """Generate the height grid of a course; the same seed gives the same course."""
    rng = np.random.default_rng(seed)
    tiles = round(cfg.size / cfg.tile)
    per_tile = round(cfg.tile / cfg.resolution)
    n = tiles * per_tile + 1
    heights = np.zeros((n, n), np.float64)
    local = (np.arange(per_tile + 1) * cfg.resolution) - cfg.tile / 2
    u, v = np.meshgrid(local, local)
    features = _tile_features(cfg, rng)
    kinds = rng.integers(0, len(cfg.features), (tiles, tiles))
    difficulty = rng.uniform(0.0, 1.0, (tiles, tiles))
    pad_heights = np.zeros((tiles, tiles))
    background = rng.uniform(0.0, cfg.background_rough, heights.shape)
    for ty in range(tiles):
        for tx in range(tiles):
            if cfg.feature_spacing and (tx + ty) % 2 == 0:
                kinds[ty, tx] = -1
                z = np.zeros_like(u)
            else:
                z = features[cfg.features[kinds[ty, tx]]](u, v, difficulty[ty, tx])
            rows = slice(ty * per_tile, (ty + 1) * per_tile + 1)
            cols = slice(tx * per_tile, (tx + 1) * per_tile + 1)
            pad = np.maximum(np.abs(u), np.abs(v)) <= cfg.pad_radius
            heights[rows, cols] = np.where(pad, z, z + background[rows, cols])
            pad_heights[ty, tx] = z[per_tile // 2, per_tile // 2]
    centres = (np.arange(tiles) + 0.5) * cfg.tile - cfg.size / 2
    cx, cy = np.meshgrid(centres, centres)
    spawnable = (np.abs(cx) <= cfg.spawn_extent) & (np.abs(cy) <= cfg.spawn_extent)
    spawn = np.stack([cx[spawnable], cy[spawnable], pad_heights[spawnable]], axis=1).astype(np.float32)
    kind_index = np.where(kinds >= 0, np.array([FEATURES.index(k) for k in cfg.features])[kinds], -1)
    return Course(heights=heights.astype(np.float32), kinds=kind_index, difficulty=difficulty, spawn_xyz=spawn,
                  config=cfg)


def flat_course(cfg: TerrainConfig = TerrainConfig()) -> Course:
    """A flat course of the same size (physics checks and debugging)."""
    tiles = round(cfg.size / cfg.tile)
    n = round(cfg.size / cfg.resolution) + 1
    centres = (np.arange(tiles) + 0.5) * cfg.tile - cfg.size / 2
    cx, cy = np.meshgrid(centres, centres)
    spawnable = (np.abs(cx) <= cfg.spawn_extent) & (np.abs(cy) <= cfg.spawn_extent)
    spawn = np.stack([cx[spawnable], cy[spawnable], np.zeros(spawnable.sum())], axis=1).astype(np.float32)
    return Course(heights=np.zeros((n, n), np.float32), kinds=np.zeros((tiles, tiles), int),
                  difficulty=np.zeros((tiles, tiles)), spawn_xyz=spawn, config=cfg)


def incline_course(cfg: TerrainConfig = TerrainConfig(), grade: float = 0.3) -> Course:
    """A plane rising along +x with slope ``grade`` (rise over run), for the slope-holding check.

    Spawn heights include room for the rover's footprint on the incline, so it drops onto it.
    """
    if not 0.0 <= grade < 1.0:
        raise ValueError(f"incline grade must lie in [0, 1), got {grade}")
    flat = flat_course(cfg)
    n = flat.heights.shape[0]
    x = np.arange(n) * cfg.resolution - cfg.size / 2
    heights = np.tile((grade * x).astype(np.float32), (n, 1))
    spawn = flat.spawn_xyz.copy()
    spawn[:, 2] = grade * spawn[:, 0] + grade * 0.4
    return Course(heights=heights, kinds=flat.kinds, difficulty=flat.difficulty, spawn_xyz=spawn, config=cfg)


def add_course(builder: newton.ModelBuilder, course: Course) -> int:
    """Add the course as one static heightfield shape seen by every world; returns the shape index."""
    cfg = course.config
    n = course.heights.shape[0]
    low, high = float(course.heights.min()), float(course.heights.max())
    if high - low < 1e-3:  # a flat course still needs a non-degenerate height range
        high = low + 1e-3
    field = newton.Heightfield(
        data=course.heights, nrow=n, ncol=n, hx=cfg.size / 2, hy=cfg.size / 2, min_z=low, max_z=high
    )
    shape_cfg = newton.ModelBuilder.ShapeConfig(mu=cfg.friction)
    return builder.add_shape_heightfield(xform=wp.transform_identity(), heightfield=field, cfg=shape_cfg,
                                         color=MARS_RED)
