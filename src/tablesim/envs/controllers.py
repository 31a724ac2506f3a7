"""Arm and gripper controllers: normalized actions in [-1, 1] -> position-actuator targets (``data.ctrl``).

Both arms are driven by MuJoCo ``<position>`` actuators (see ``assets/robot/baxter.xml``), so a controller only
writes joint targets; physics tracks them. Two controllers, one per ``control_mode``:

- ``JointDeltaController`` (``joint_delta``): action (16,) = per arm [7 joint deltas, gripper], left arm first.
  Each joint target moves by at most ``step`` rad per control step and stays inside the joint range.
- ``EEDeltaController`` (``ee_delta``): action (10,) = per arm [dx, dy, dz, dyaw, gripper], left arm first.
  The grip site (``<side>_grip_site``, between the finger pads) moves by at most ``pos_step`` m per axis in
  the world frame and turns by at most ``yaw_step`` rad about world z; joint targets come from damped
  least-squares inverse kinematics on MuJoCo's site Jacobian, clipped to the joint ranges.

The gripper entry is absolute: -1 = closed, +1 = fully open (0.045 m per finger), linear in between.
Controllers hold no randomness; ``reset(model, data)`` binds them to a freshly composed model.
"""

from __future__ import annotations

import mujoco
import numpy as np

from tablesim.errors import construct, unknown
from tablesim.geometry import rot_z
from tablesim.kinematics import (  # noqa: F401  (re-exported: controllers' public kinematics)
    DOWN,
    IK_DAMPING,
    IK_ITERS,
    IK_TOL_POS,
    IK_TOL_ROT,
    LIMIT_MARGIN,
    ArmIndex,
    arm_index,
    dls_ik,
    down_rotation,
    forward,
    rotation_error,
    site_pose,
)

SIDES = ("left", "right")
GRIPPER_OPEN = 0.045  # m, opening of each finger at ctrl = open (pads 94 mm apart)
JOINT_STEP = 0.05  # rad per control step at |action| = 1 (joint_delta)
JOINT_LEAD = 2.0  # joint targets stay within JOINT_LEAD * step of the measured joint (no wind-up when blocked)
EE_POS_STEP = 0.02  # m per control step and axis at |action| = 1 (ee_delta)
EE_YAW_STEP = 0.15  # rad per control step at |action| = 1 (ee_delta)
EE_MAX_LEAD = 0.04  # m: commanded grip-site position at most this far from where the joint targets put it
IK_MAX_JOINT_STEP = 0.15  # rad: largest change of a joint target in one ee_delta control step


def gripper_target(a: float) -> float:
    """Finger opening target (m) of a gripper action ``a`` in [-1, 1]: -1 closed, +1 open."""
    return float((np.clip(a, -1.0, 1.0) + 1.0) * 0.5 * GRIPPER_OPEN)


# ----------------------------------------------------------------------------------------- controllers


class JointDeltaController:
    """``joint_delta``: action (16,) = per arm [7 joint deltas in [-1, 1] x ``step`` rad, gripper]."""

    name = "joint_delta"
    action_dim = 16

    def __init__(self, step: float = JOINT_STEP):
        self.step = float(step)
        self.arms: tuple[ArmIndex, ...] = ()

    def reset(self, model, data) -> None:
        self.arms = tuple(arm_index(model, s) for s in SIDES)

    def apply(self, model, data, action: np.ndarray) -> None:
        """Write new joint and gripper targets into ``data.ctrl`` from ``action`` (16,) in [-1, 1]."""
        for arm, a in zip(self.arms, np.split(np.asarray(action, dtype=np.float64), 2)):
            q = data.qpos[arm.qpos]
            lead = JOINT_LEAD * self.step
            target = np.clip(data.ctrl[arm.act], q - lead, q + lead) + self.step * np.clip(a[:7], -1.0, 1.0)
            data.ctrl[arm.act] = np.clip(target, arm.low, arm.high)
            data.ctrl[arm.gripper_act] = gripper_target(a[7])


class EEDeltaController:
    """``ee_delta``: action (10,) = per arm [dx, dy, dz, dyaw, gripper] in [-1, 1].

    Translation steps are ``pos_step`` m (world axes), yaw steps ``yaw_step`` rad about world z. The
    commanded grip-site pose is kept between steps (so IK residuals do not accumulate into drift); the
    commanded position stays within ``EE_MAX_LEAD`` m of the forward kinematics of the joint targets, so an
    arm held back by a joint limit or an obstacle does not wind up. With ``orientation="down"`` the command
    starts with the approach axis straight down (the yaw closest to the arm's pose at reset), with
    ``"keep"`` at the grip site's orientation at reset.
    """

    name = "ee_delta"
    action_dim = 10

    def __init__(self, pos_step: float = EE_POS_STEP, yaw_step: float = EE_YAW_STEP, orientation: str = "down"):
        if orientation not in ("down", "keep"):
            raise unknown("ee orientation", orientation, ("down", "keep"))
        self.pos_step, self.yaw_step, self.orientation = float(pos_step), float(yaw_step), orientation
        self.arms: tuple[ArmIndex, ...] = ()
        self.R_cmd: list[np.ndarray] = []
        self.p_cmd: list[np.ndarray] = []
        self._scratch = None

    def reset(self, model, data) -> None:
        self.arms = tuple(arm_index(model, s) for s in SIDES)
        self._scratch = mujoco.MjData(model)
        self._scratch.qpos[:] = data.qpos
        self.R_cmd, self.p_cmd = [], []
        for arm in self.arms:
            p, R = forward(model, self._scratch, arm, data.ctrl[arm.act])
            self.R_cmd.append(down_rotation(R) if self.orientation == "down" else R)
            self.p_cmd.append(p)

    def apply(self, model, data, action: np.ndarray) -> None:
        """Solve IK for each arm's stepped grip-site pose; write joint and gripper targets to ``data.ctrl``."""
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        for k, (arm, b) in enumerate(zip(self.arms, np.split(a, 2))):
            q0 = data.ctrl[arm.act].copy()
            pos, _ = forward(model, self._scratch, arm, q0)
            lead = self.p_cmd[k] + self.pos_step * b[:3] - pos
            self.p_cmd[k] = pos + lead * min(1.0, EE_MAX_LEAD / max(np.linalg.norm(lead), 1e-12))
            self.R_cmd[k] = rot_z(self.yaw_step * b[3]) @ self.R_cmd[k]
            q = dls_ik(model, self._scratch, arm, q0, self.p_cmd[k], self.R_cmd[k], max_step=IK_MAX_JOINT_STEP)
            data.ctrl[arm.act] = q
            data.ctrl[arm.gripper_act] = gripper_target(b[4])


CONTROLLERS = {"joint_delta": JointDeltaController, "ee_delta": EEDeltaController}


def make_controller(control_mode: str, **kwargs):
    """The controller of ``control_mode`` (``joint_delta`` or ``ee_delta``)."""
    if control_mode not in CONTROLLERS:
        raise unknown("control_mode", control_mode, CONTROLLERS)
    return construct(CONTROLLERS[control_mode], f"control_mode {control_mode!r}", kwargs)


# ----------------------------------------------------------------------------------------- ready pose

READY_SITE = (0.5, 0.55, 1.0)  # m: left grip site of the ready pose (right arm mirrored in y), gripper down
READY_SEED = (0.0, 0.0, -0.5, 0.0, 0.5, 0.0, 0.0)  # rad added to the home pose (left; mirrored for the right)


def ready_pose(model: mujoco.MjModel, side: str) -> np.ndarray:
    """Arm joints (7,) rad of the ``ready`` pose: grip site at ``READY_SITE`` (y mirrored for the right arm),
    approach axis down, elbow bent away from the singular stretched ``home`` keyframe, so Cartesian steps in
    every direction are well conditioned from the first step."""
    data = mujoco.MjData(model)
    key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "home")
    if key >= 0:
        mujoco.mj_resetDataKeyframe(model, data, key)
    arm = arm_index(model, side)
    sign = 1.0 if side == "left" else -1.0
    q0 = data.qpos[arm.qpos].copy()
    _, R = forward(model, data, arm, q0)
    seed = q0 + np.array(READY_SEED) * np.array([sign, 1, sign, 1, sign, 1, sign])
    target = np.array(READY_SITE) * [1.0, sign, 1.0]
    return dls_ik(model, data, arm, seed, target, down_rotation(R), iters=300)
