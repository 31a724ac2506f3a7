"""Policies for the tablesim envs: a scripted top-down grasp from ground-truth poses, and a random one.

``ScriptedGraspPolicy`` drives ``control_mode="ee_delta"`` (action (10,) = per arm [dx, dy, dz, dyaw,
gripper]) for ``task="pick"``. It reads only ``info`` - the target instance, the objects' labels and
``T_world_obj``, and the grip-site poses ``T_world_grip`` - so the same policy can later run on perceived
poses. Phases: ``above`` (move at a safe height over the grasp point, open, turn the fingers across the
object's narrowest width), ``descend``, ``close``, ``lift``, then ``hold``. The arm on the target's side
(world y >= 0: left) does the grasp; the other arm stays put.
"""

from __future__ import annotations

import numpy as np

from tablesim.catalog import Catalog, load_catalog
from tablesim.envs.controllers import EE_POS_STEP, EE_YAW_STEP
from tablesim.envs.tasks import footprint_width
from tablesim.geometry import transform

SAFE_Z = 0.98  # m: travel height of the grip site over the table (above every object of the catalog)
ABOVE_CLEARANCE = 0.10  # m above the grasp point where the descent starts (at least SAFE_Z on the way there)
GRASP_HEIGHT_MIN = 0.025  # m: grip site at least this far above the object's bottom (pad tips clear the board)
LIFT = 0.20  # m: grip site rise after closing (success needs the object 0.10 m up)
POS_TOL = 0.008  # m: a phase's waypoint counts as reached within this distance
YAW_TOL = 0.05  # rad
DESCEND_SPEED = 0.5  # fraction of the full step while descending: the arm lags less, fingers land around
CLOSE_STEPS = 5  # control steps the gripper gets to close before lifting
MAX_PHASE_STEPS = {"above": 60, "descend": 25, "close": CLOSE_STEPS, "lift": 30}


def wrap_half_turn(angle: float) -> float:
    """Angle (rad) wrapped to [-pi/2, pi/2): a parallel gripper is the same turned by pi."""
    return float((angle + np.pi / 2) % np.pi - np.pi / 2)


def grasp_plan(points_world: np.ndarray) -> tuple[np.ndarray, float]:
    """Grip-site position (3,) m and closing yaw (rad, world z) for a top-down grasp of world points (n, 3):
    centred on the footprint, fingers closing across its narrowest width, at mid-height (at least
    ``GRASP_HEIGHT_MIN`` above the bottom)."""
    _, yaw = footprint_width(points_world)
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.array([[c, -s], [s, c]])  # columns: closing direction, along the fingers
    local = points_world[:, :2] @ R
    centre = R @ ((local.min(0) + local.max(0)) / 2.0)
    zmin, zmax = points_world[:, 2].min(), points_world[:, 2].max()
    z = zmin + max(0.5 * (zmax - zmin), GRASP_HEIGHT_MIN)
    return np.array([centre[0], centre[1], z]), yaw


class ScriptedGraspPolicy:
    """Top-down grasp of ``info["target_instance"]`` with ``ee_delta`` actions, from ground-truth poses."""

    def __init__(self, catalog: Catalog | None = None, pos_step: float = EE_POS_STEP, yaw_step: float = EE_YAW_STEP):
        self.catalog = catalog or load_catalog()
        self.pos_step, self.yaw_step = pos_step, yaw_step
        self.reset()

    def reset(self) -> None:
        self.phase, self.phase_steps = "above", 0
        self.side = None
        self.grasp_pos, self.grasp_yaw = None, 0.0
        self.cmd_pos, self.cmd_yaw = None, 0.0  # what the ee_delta controller has been told so far

    def _plan(self, info: dict) -> None:
        objs = info["objects"]
        k = int(np.flatnonzero(objs["instance_id"] == info["target_instance"])[0])
        pts = transform(objs["T_world_obj"][k], self.catalog.get(objs["label"][k]).model_points)
        self.grasp_pos, self.grasp_yaw = grasp_plan(pts)
        self.side = 0 if self.grasp_pos[1] >= 0 else 1

    def waypoint(self, grip_pos: np.ndarray) -> np.ndarray:
        """The grip-site position (3,) m the current phase heads for."""
        g = self.grasp_pos
        if self.phase == "above":
            far = np.linalg.norm(grip_pos[:2] - g[:2]) > 0.03
            return np.array([g[0], g[1], max(SAFE_Z, g[2] + ABOVE_CLEARANCE) if far else g[2] + ABOVE_CLEARANCE])
        if self.phase in ("descend", "close"):
            return g.copy()
        return g + [0.0, 0.0, LIFT]

    def _advance(self, reached: bool) -> None:
        self.phase_steps += 1
        order = ("above", "descend", "close", "lift", "hold")
        limit = MAX_PHASE_STEPS.get(self.phase)
        done = (self.phase == "close" and self.phase_steps >= CLOSE_STEPS) or (self.phase != "close" and reached)
        if self.phase != "hold" and (done or (limit is not None and self.phase_steps >= limit)):
            self.phase, self.phase_steps = order[order.index(self.phase) + 1], 0

    def __call__(self, obs: dict, info: dict) -> np.ndarray:
        """Action (10,) float32 in [-1, 1] for the current step.

        Steps are planned from the commanded grip-site pose (the sum of the steps sent, as the controller
        keeps it), not the measured one, so the arm's tracking lag does not make the loop oscillate; a
        waypoint counts as reached when the measured pose is there too."""
        T = info["T_world_grip"][0 if self.side is None else self.side]
        if self.grasp_pos is None:
            self._plan(info)
            T = info["T_world_grip"][self.side]
            self.cmd_pos, self.cmd_yaw = T[:3, 3].copy(), float(np.arctan2(T[1, 1], T[0, 1]))
        pos = T[:3, 3]
        wp = self.waypoint(self.cmd_pos)
        action = np.zeros(10, np.float32)
        a = action[5 * self.side : 5 * self.side + 5]
        speed = DESCEND_SPEED if self.phase == "descend" else 1.0
        a[:3] = np.clip((wp - self.cmd_pos) / self.pos_step, -speed, speed)
        a[3] = np.clip(wrap_half_turn(self.grasp_yaw - self.cmd_yaw) / self.yaw_step, -1.0, 1.0)
        a[4] = 1.0 if self.phase in ("above", "descend") else -1.0
        action[5 * (1 - self.side) + 4] = 1.0  # the other gripper stays open
        self.cmd_pos = self.cmd_pos + self.pos_step * a[:3]
        self.cmd_yaw += self.yaw_step * float(a[3])
        yaw = np.arctan2(T[1, 1], T[0, 1])
        reached = np.linalg.norm(wp - pos) < POS_TOL and abs(wrap_half_turn(self.grasp_yaw - yaw)) < YAW_TOL
        self._advance(reached)
        return action


class RandomPolicy:
    """Uniform random actions from the env's action space (seeded)."""

    def __init__(self, action_space, seed: int = 0):
        self.action_space = action_space
        self.action_space.seed(seed)

    def reset(self) -> None:
        pass

    def __call__(self, obs: dict, info: dict) -> np.ndarray:
        return self.action_space.sample()


def run_episode(env, policy, seed: int, max_steps: int | None = None) -> dict:
    """Run one episode of ``policy`` in ``env`` from ``reset(seed=seed)``; returns success, steps, return."""
    obs, info = env.reset(seed=seed)
    policy.reset()
    total, steps, done = 0.0, 0, False
    while not done and (max_steps is None or steps < max_steps):
        obs, reward, terminated, truncated, info = env.step(policy(obs, info))
        total, steps, done = total + reward, steps + 1, terminated or truncated
    return {"success": bool(info.get("success", False)), "steps": steps, "return": total,
            "target": info.get("target_label", ""), "lift": float(info.get("lift", 0.0))}
