"""Object placement on the boards and object hues: pure numpy, no MuJoCo.

- ``Surface``: a horizontal board (a base scene's ``workspace`` site) objects may be placed on;
- ``layout_spread`` (no overlaps, stable resting poses, uniform yaw; the thesis) and ``layout_clutter`` (a tight
  cluster along the camera's line of sight, some dropped tilted, so they touch, lean and occlude) give each
  object its initial ``Placement``;
- ``sample_hues`` / ``sample_colours``: unique hues evenly around the circle, away from the background's.

Frames: world z up; ``T_world_obj`` maps model points (metres, model frame at the bounding-box centre) into the
world.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tablesim.catalog import ObjectClass
from tablesim.errors import LayoutError
from tablesim.geometry import hsv255_to_rgb, hue_distance, make_pose, quat_to_mat, rot_z

#: Hue margin (degrees) kept from every saturated background colour.
HUE_MARGIN_DEG = 15.0
SV_RANGE = (120, 180)  # the thesis' rule for saturation and value, of 255
SPAWN_LIFT = 0.002  # m above the support when spawned


# ------------------------------------------------------------------------------------------- surfaces


@dataclass(frozen=True)
class Surface:
    """A horizontal board objects may be placed on: centre (3,) at the top surface, yaw axes, half sizes."""

    name: str
    centre: np.ndarray
    axes: np.ndarray  # (2, 2): columns are the site's x and y axes in world xy
    half: np.ndarray  # (2,) half extents in m

    @property
    def area(self) -> float:
        return float(4.0 * self.half[0] * self.half[1])

    def to_world(self, uv: np.ndarray) -> np.ndarray:
        """World xy of local board coordinates ``uv`` (..., 2) in metres from the centre."""
        return self.centre[:2] + uv @ self.axes.T


# ----------------------------------------------------------------------------------------------- hues


def hue_margin(n: int) -> float:
    """Margin kept from background hues: ``HUE_MARGIN_DEG``, shrunk for many objects to stay feasible."""
    return min(HUE_MARGIN_DEG, 90.0 / n)


def sample_hues(n: int, background: np.ndarray, rng: np.random.Generator, tries: int = 500) -> np.ndarray:
    """N hues (degrees) split evenly around the circle from a random start, all ``hue_margin(n)`` away
    from every background hue (the thesis rule; the start is redrawn until that holds)."""
    margin = hue_margin(n)
    for _ in range(tries):
        hues = (rng.uniform(0.0, 360.0) + np.arange(n) * 360.0 / n) % 360.0
        if len(background) == 0 or hue_distance(hues[:, None], background[None, :]).min() >= margin:
            return hues
    raise LayoutError(
        f"could not find {n} hues {margin:.1f} deg away from the background hues {background.round(1).tolist()}"
    )


def sample_colours(hues: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """RGBA (n, 4) in [0, 1] for ``hues``; saturation and value uniform in ``SV_RANGE`` (of 255)."""
    sv = rng.integers(SV_RANGE[0], SV_RANGE[1] + 1, size=(len(hues), 2))
    rgb = hsv255_to_rgb(np.column_stack([hues, sv]))
    return np.column_stack([rgb, np.ones(len(hues))])



# -------------------------------------------------------------------------------------------- layouts


@dataclass(frozen=True)
class Placement:
    """How an object starts: its class, initial ``T_world_obj`` and the surface index it belongs to."""

    cls: ObjectClass
    T_world_obj: np.ndarray
    surface: int


def _footprint(cls: ObjectClass, R: np.ndarray) -> tuple[np.ndarray, float, float, float]:
    """For the object rotated by ``R``: footprint centre offset (2,), footprint radius, bottom and top z
    of the rotated model (m, relative to the model origin)."""
    P = cls.vertices @ R.T
    c = (P[:, :2].min(0) + P[:, :2].max(0)) / 2.0
    return c, float(np.linalg.norm(P[:, :2] - c, axis=1).max()), float(P[:, 2].min()), float(P[:, 2].max())


def _rest_rotation(cls: ObjectClass, rng: np.random.Generator, upright: float = 0.0) -> np.ndarray:
    """A stable resting orientation turned by a uniform yaw: with probability ``upright`` the pose closest
    to upright (model z up), otherwise one drawn by its drop probability."""
    if rng.uniform() < upright:
        k = int(np.argmax([np.trace(T[:3, :3]) for T in cls.stable_poses]))
    else:
        k = rng.choice(len(cls.stable_probs), p=cls.stable_probs)
    return rot_z(rng.uniform(-math.pi, math.pi)) @ cls.stable_poses[k][:3, :3]


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    """Uniform random rotation (normalized Gaussian quaternion)."""
    q = rng.normal(size=4)
    return quat_to_mat(q / np.linalg.norm(q))


def layout_spread(
    classes, surfaces, rng, gap: float, upright: float = 0.0, tries: int = 200, restarts: int = 30
) -> list[Placement]:
    """Stable poses at non-overlapping positions (footprint circles ``gap`` apart) on the surfaces.

    Objects are placed largest first by rejection sampling; when one finds no room the whole layout restarts.
    """
    rotations = [_rest_rotation(c, rng, upright) for c in classes]
    feet = [_footprint(c, R) for c, R in zip(classes, rotations)]
    need = sum(math.pi * (r + gap / 2) ** 2 for _, r, _, _ in feet)
    room = sum(s.area for s in surfaces)
    if need > 0.5 * room:
        raise LayoutError(
            f"{len(classes)} objects need about {need:.3f} m^2 of board without overlaps, but the workspace "
            f"holds {room:.3f} m^2 (at most half can be filled); use fewer objects"
        )
    order = sorted(range(len(classes)), key=lambda i: -feet[i][1])
    for _ in range(restarts):
        spots = _place_discs([feet[i][1] for i in order], surfaces, rng, gap, tries)
        if spots is not None:
            break
    else:
        raise LayoutError(
            f"could not place {len(classes)} objects without overlaps on {room:.3f} m^2 of workspace "
            f"in {restarts} attempts; use fewer objects"
        )
    out: list[Placement | None] = [None] * len(classes)
    for i, (k, xy) in zip(order, spots):
        c, _, zmin, _ = feet[i]
        pos = np.array([*(xy - c), surfaces[k].centre[2] - zmin + SPAWN_LIFT])
        out[i] = Placement(classes[i], make_pose(rotations[i], pos), k)
    return out


def _place_discs(radii, surfaces, rng, gap: float, tries: int):
    """(surface index, world xy) for discs of ``radii`` inside the surfaces, ``gap`` apart; None if stuck."""
    placed: list[tuple[int, np.ndarray, float]] = []
    for r in radii:
        spot = _free_spot(r, surfaces, rng, gap, tries, placed)
        if spot is None:
            return None
        placed.append((*spot, r))
    return [(k, xy) for k, xy, _ in placed]


def _free_spot(r: float, surfaces, rng, gap: float, tries: int, placed) -> tuple[int, np.ndarray] | None:
    """A random (surface index, world xy) for a disc of radius ``r`` inside a surface, ``gap`` clear of the
    ``placed`` discs ``(surface, xy, radius)``; None after ``tries`` misses."""
    weights = np.array([s.area for s in surfaces]) / sum(s.area for s in surfaces)
    for _ in range(tries):
        k = int(rng.choice(len(surfaces), p=weights))
        s = surfaces[k]
        if np.any(s.half <= r):
            continue
        xy = s.to_world(rng.uniform(-(s.half - r), s.half - r))
        if all(k != k2 or np.linalg.norm(xy - xy2) >= r + r2 + gap for k2, xy2, r2 in placed):
            return k, xy
    return None


def place_clear_of(radii, surfaces, rng, placements, gap: float, tries: int = 100) -> list:
    """For each disc of ``radii`` (m, in order) a spot ``(surface index, world xy)`` on the boards, ``gap`` clear
    of the placements' footprints (discs of half their diameter) and of the discs placed before it; None for a
    disc that finds none in ``tries`` draws (an unlabelled extra left out, not a failed layout)."""
    placed = [(p.surface, p.T_world_obj[:2, 3], 0.5 * p.cls.diameter) for p in placements]
    out = []
    for r in radii:
        spot = _free_spot(r, surfaces, rng, gap, tries, placed)
        out.append(spot)
        if spot is not None:
            placed.append((*spot, r))
    return out


def layout_clutter(
    classes, surfaces, rng, camera_pos, radius: float, tilted: float, upright: float = 0.0
) -> list[Placement]:
    """A tight cluster stretched along the camera's line of sight; objects stacked in z where their
    footprints overlap so nothing starts inside anything, some tilted so they lean after the drop."""
    s = surfaces[int(rng.integers(len(surfaces)))]
    k = next(i for i, t in enumerate(surfaces) if t is s)
    margin = np.maximum(s.half - radius - 0.04, 0.0)
    centre = s.to_world(rng.uniform(-margin, margin))
    view = centre - camera_pos[:2]
    view /= np.linalg.norm(view)
    across = np.array([-view[1], view[0]])
    out, columns = [], []  # columns: (xy, radius, top z)
    for cls in classes:
        R = _random_rotation(rng) if rng.uniform() < tilted else _rest_rotation(cls, rng, upright)
        c, r, zmin, zmax = _footprint(cls, R)
        for _ in range(50):
            xy = centre + rng.uniform(-radius, radius) * view + rng.uniform(-0.6, 0.6) * radius * across
            if all(np.linalg.norm(xy - xy2) >= 0.5 * (r + r2) for xy2, r2, _ in columns):
                break
        floor = s.centre[2]
        for xy2, r2, top in columns:
            if np.linalg.norm(xy - xy2) < r + r2:
                floor = max(floor, top + 0.004)
        z = floor - zmin + SPAWN_LIFT
        columns.append((xy, r, z + zmax))
        out.append(Placement(cls, make_pose(R, np.array([*(xy - c), z])), k))
    return out

