"""Tasks: what an episode asks for. A task adds observation keys, reward, termination and info to the env.

After dm_control's physics/task split, a task never steps physics; it reads a ``tablesim.scene.Scene``
(``model``, ``data``, ``objects``, ``T_world_obj``) handed to it, so it can be tested on any scene:

    task.reset(scene, rng)          # after the scene is composed and settled
    task.after_step(scene)          # after each control step
    task.reward(scene) -> (float, terms), task.terminated(), task.info(scene), task.observation(...)

- ``ObserveTask`` (``observe``): no reward, never terminates; for perception and tracking.
- ``PickTask`` (``pick``): a target object chosen at reset (its class in the observation); dense reward
  ``reach_weight * reach + grasp_weight * grasp + lift_weight * lift`` (+ ``success_bonus`` on success) with
  ``reach = 1 - tanh(reach_scale * d)`` (d: nearest grip site to the object centre, m), ``grasp`` = 1 when
  the fingers of one gripper both touch the target, ``lift = clip(rise / lift_height, 0, 1)`` while grasped;
  success when the target is held ``lift_height`` (10 cm) above its resting height for ``hold_steps``
  consecutive control steps. Targets are drawn among objects whose narrowest footprint is at most
  ``MAX_GRASP_WIDTH`` (the open gripper takes 94 mm); scenes without one are redrawn (``accepts``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np
from gymnasium import spaces

from tablesim.errors import construct, unknown
from tablesim.geometry import transform

SIDES = ("left", "right")
MAX_GRASP_WIDTH = 0.08  # m: widest footprint (across the closing direction) the open gripper (94 mm) takes
YAW_SAMPLES = 36  # closing directions tried over 180 degrees to find an object's narrowest width


def footprint_width(points_world: np.ndarray, samples: int = YAW_SAMPLES) -> tuple[float, float]:
    """Narrowest horizontal width (m) of world points (n, 3) and the yaw (rad, world z) of that direction."""
    yaws = np.linspace(0.0, np.pi, samples, endpoint=False)
    dirs = np.stack([np.cos(yaws), np.sin(yaws)], axis=1)
    proj = points_world[:, :2] @ dirs.T
    widths = proj.max(0) - proj.min(0)
    k = int(np.argmin(widths))
    return float(widths[k]), float(yaws[k])


def object_points_world(scene, obj) -> np.ndarray:
    """Model surface points (n, 3) of ``obj`` in the world frame at the current state, m."""
    return transform(scene.T_world_obj(obj), obj.cls.model_points)


def finger_geoms(model, side: str) -> tuple[np.ndarray, np.ndarray]:
    """Geom ids of the two fingers (l, r) of one gripper."""
    out = []
    for f in ("l", "r"):
        body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"{side}_finger_{f}_link")
        out.append(np.flatnonzero(model.geom_bodyid == body))
    return out[0], out[1]


def touching(data, geoms_a: np.ndarray, geom_b) -> bool:
    """True when any geom in ``geoms_a`` is in contact with ``geom_b`` (one geom id, or several: an object's
    convex collision parts)."""
    geoms_b = np.atleast_1d(geom_b)
    for con in data.contact[: data.ncon]:
        g1, g2 = int(con.geom[0]), int(con.geom[1])
        if (g1 in geoms_b and g2 in geoms_a) or (g2 in geoms_b and g1 in geoms_a):
            return True
    return False


class ObserveTask:
    """``observe``: no reward, no termination; objects stay where physics puts them."""

    name = "observe"

    def observation_space(self, max_objects: int, num_categories: int, state: bool) -> dict[str, spaces.Space]:
        return {}

    def accepts(self, scene) -> bool:
        return True

    def reset(self, scene, rng: np.random.Generator) -> None:
        pass

    def after_step(self, scene) -> None:
        pass

    def observation(self, scene, max_objects: int, state: bool) -> dict[str, np.ndarray]:
        return {}

    def reward(self, scene) -> tuple[float, dict[str, float]]:
        return 0.0, {}

    def terminated(self) -> bool:
        return False

    def info(self, scene) -> dict:
        return {}


@dataclass
class PickTask:
    """``pick``: grasp the target object and hold it ``lift_height`` m above where it rested."""

    reach_weight: float = 1.0
    grasp_weight: float = 1.0
    lift_weight: float = 2.0
    success_bonus: float = 5.0
    reach_scale: float = 5.0  # 1/m
    lift_height: float = 0.10  # m
    hold_steps: int = 3
    terminate_on_success: bool = True
    name: str = field(default="pick", init=False)

    def __post_init__(self):
        self.target: int = 1  # instance id
        self.rest_z = 0.0
        self._held = 0
        self._fingers: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self._sites: list[int] = []

    def observation_space(self, max_objects: int, num_categories: int, state: bool) -> dict[str, spaces.Space]:
        out = {"target_category": spaces.Discrete(num_categories + 1)}
        if state:
            out["target_mask"] = spaces.Box(0, 1, (max_objects,), np.uint8)
        return out

    @staticmethod
    def graspable(scene) -> np.ndarray:
        """Indices of the objects whose narrowest footprint the open gripper can take."""
        widths = np.array([footprint_width(object_points_world(scene, o))[0] for o in scene.objects])
        return np.flatnonzero(widths <= MAX_GRASP_WIDTH)

    def accepts(self, scene) -> bool:
        """A scene suits the task when it holds a graspable object (the env redraws it otherwise)."""
        return len(self.graspable(scene)) > 0

    def reset(self, scene, rng: np.random.Generator) -> None:
        """Choose the target uniformly among the graspable objects (the first object if there is none)."""
        fits = self.graspable(scene)
        pick = int(rng.choice(fits)) if len(fits) else 0
        self.target = scene.objects[pick].instance_id
        self.rest_z = float(scene.T_world_obj(self.target_object(scene))[2, 3])
        self._held = 0
        self._fingers = {s: finger_geoms(scene.model, s) for s in SIDES}
        self._sites = [mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_SITE, f"{s}_grip_site") for s in SIDES]

    def target_object(self, scene):
        return scene.objects[self.target - 1]

    def is_grasped(self, scene) -> bool:
        """Both fingers of one gripper touch the target."""
        geom = self.target_object(scene).collision_geoms
        d = scene.data
        return any(touching(d, fl, geom) and touching(d, fr, geom) for fl, fr in self._fingers.values())

    def lift(self, scene) -> float:
        """Rise (m) of the target's centre above its resting height at reset."""
        return float(scene.T_world_obj(self.target_object(scene))[2, 3] - self.rest_z)

    def reach_distance(self, scene) -> float:
        """Distance (m) from the nearest grip site to the target's centre."""
        p = scene.T_world_obj(self.target_object(scene))[:3, 3]
        return float(min(np.linalg.norm(scene.data.site_xpos[s] - p) for s in self._sites))

    def after_step(self, scene) -> None:
        lifted = self.lift(scene) >= self.lift_height and self.is_grasped(scene)
        self._held = self._held + 1 if lifted else 0

    @property
    def success(self) -> bool:
        return self._held >= self.hold_steps

    def terms(self, scene) -> dict[str, float]:
        grasp = float(self.is_grasped(scene))
        return {
            "reach": float(1.0 - np.tanh(self.reach_scale * self.reach_distance(scene))),
            "grasp": grasp,
            "lift": grasp * float(np.clip(self.lift(scene) / self.lift_height, 0.0, 1.0)),
        }

    def reward(self, scene) -> tuple[float, dict[str, float]]:
        t = self.terms(scene)
        r = self.reach_weight * t["reach"] + self.grasp_weight * t["grasp"] + self.lift_weight * t["lift"]
        return float(r + (self.success_bonus if self.success else 0.0)), t

    def terminated(self) -> bool:
        return self.terminate_on_success and self.success

    def observation(self, scene, max_objects: int, state: bool) -> dict[str, np.ndarray]:
        out = {"target_category": np.int64(self.target_object(scene).cls.category_id)}
        if state:
            mask = np.zeros(max_objects, np.uint8)
            mask[self.target - 1] = 1
            out["target_mask"] = mask
        return out

    def info(self, scene) -> dict:
        terms = self.terms(scene)
        return {
            "target_instance": int(self.target),
            "target_label": self.target_object(scene).cls.name,
            "reward_terms": terms,
            "is_grasped": bool(terms["grasp"]),
            "lift": self.lift(scene),
            "success": self.success,
        }


TASKS = {"observe": ObserveTask, "pick": PickTask}


def make_task(task: str, **kwargs):
    """The task called ``task`` (``observe`` or ``pick``) with keyword options for its fields."""
    if task not in TASKS:
        raise unknown("task", task, TASKS)
    return construct(TASKS[task], f"task {task!r}", kwargs)
