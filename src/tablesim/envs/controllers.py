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

from dataclasses import dataclass

import mujoco
import numpy as np

from tablesim.errors import AssetError, unknown
from tablesim.geometry import rot_z
from tablesim.scene import ARM_JOINTS

SIDES = ("left", "right")
GRIPPER_OPEN = 0.045  # m, opening of each finger at ctrl = open (pads 94 mm apart)
JOINT_STEP = 0.05  # rad per control step at |action| = 1 (joint_delta)
JOINT_LEAD = 2.0  # joint targets stay within JOINT_LEAD * step of the measured joint (no wind-up when blocked)
EE_POS_STEP = 0.02  # m per control step and axis at |action| = 1 (ee_delta)
EE_YAW_STEP = 0.15  # rad per control step at |action| = 1 (ee_delta)
EE_MAX_LEAD = 0.04  # m: commanded grip-site position at most this far from where the joint targets put it
IK_MAX_JOINT_STEP = 0.15  # rad: largest change of a joint target in one ee_delta control step
IK_ITERS = 25
IK_DAMPING = 0.05  # damped least squares lambda (m / rad)
IK_TOL_POS = 2e-4  # m
IK_TOL_ROT = 2e-3  # rad
LIMIT_MARGIN = 1e-3  # rad kept from the joint limits by every target
DOWN = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # grip-site frame, z (approach) down


@dataclass(frozen=True)
class ArmIndex:
    """Indices of one arm in a compiled model (all arrays (7,) in ``ARM_JOINTS`` order)."""

    side: str
    qpos: np.ndarray  # qpos addresses of the 7 arm joints
    dof: np.ndarray  # dof addresses (columns of Jacobians)
    act: np.ndarray  # position actuator ids
    low: np.ndarray  # joint range, rad
    high: np.ndarray
    gripper_act: int  # gripper actuator id (target opening of each finger, m)
    finger_qpos: int  # qpos address of the driven finger (opening, m)
    site: int  # grip site id


def _id(model, kind, name: str) -> int:
    i = mujoco.mj_name2id(model, kind, name)
    if i < 0:
        raise AssetError(f"expected {kind.name[6:].lower()} {name!r} in the robot model, found none")
    return i


def arm_index(model: mujoco.MjModel, side: str) -> ArmIndex:
    """The ``ArmIndex`` of ``side`` ("left" or "right") in ``model``."""
    names = [n for n in ARM_JOINTS if n.startswith(side + "_")]
    jnt = np.array([_id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in names])
    act = np.array([_id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in names])
    finger = _id(model, mujoco.mjtObj.mjOBJ_JOINT, f"{side}_finger_l")
    return ArmIndex(
        side=side,
        qpos=model.jnt_qposadr[jnt].copy(),
        dof=model.jnt_dofadr[jnt].copy(),
        act=act,
        low=model.jnt_range[jnt, 0] + LIMIT_MARGIN,
        high=model.jnt_range[jnt, 1] - LIMIT_MARGIN,
        gripper_act=_id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, f"{side}_gripper"),
        finger_qpos=int(model.jnt_qposadr[finger]),
        site=_id(model, mujoco.mjtObj.mjOBJ_SITE, f"{side}_grip_site"),
    )


def gripper_target(a: float) -> float:
    """Finger opening target (m) of a gripper action ``a`` in [-1, 1]: -1 closed, +1 open."""
    return float((np.clip(a, -1.0, 1.0) + 1.0) * 0.5 * GRIPPER_OPEN)


# ----------------------------------------------------------------------------------------- kinematics


def site_pose(model, data, site: int) -> tuple[np.ndarray, np.ndarray]:
    """World position (3,) m and rotation (3, 3) of a site after ``mj_kinematics`` on ``data``."""
    return data.site_xpos[site].copy(), data.site_xmat[site].reshape(3, 3).copy()


def rotation_error(R: np.ndarray, R_target: np.ndarray) -> np.ndarray:
    """World-frame rotation vector (3,) rad that turns ``R`` into ``R_target`` (both (3, 3))."""
    q, qt, res = np.zeros(4), np.zeros(4), np.zeros(3)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R).ravel())
    mujoco.mju_mat2Quat(qt, np.ascontiguousarray(R_target).ravel())
    mujoco.mju_subQuat(res, qt, q)  # q * quat(res) = qt, res in the local frame of q
    return R @ res


def forward(model, data, arm: ArmIndex, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Grip-site pose (position (3,), rotation (3, 3)) with the arm's joints at ``q`` (7,) rad.

    ``data`` is a scratch ``MjData``: its ``qpos`` is overwritten."""
    data.qpos[arm.qpos] = q
    mujoco.mj_kinematics(model, data)
    return site_pose(model, data, arm.site)


def dls_ik(
    model,
    data,
    arm: ArmIndex,
    q0: np.ndarray,
    target_pos: np.ndarray,
    target_R: np.ndarray,
    iters: int = IK_ITERS,
    max_step: float = np.inf,
) -> np.ndarray:
    """Joint vector (7,) rad, within the joint ranges, that puts the grip site at ``target_pos`` (3,) m with
    rotation ``target_R`` (3, 3), by damped least squares from ``q0`` (7,) on MuJoCo's site Jacobian.

    The result differs from ``q0`` by at most ``max_step`` per joint. ``data`` is a scratch ``MjData``."""
    jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    q = np.clip(np.asarray(q0, dtype=np.float64), arm.low, arm.high)
    lo, hi = np.maximum(arm.low, q0 - max_step), np.minimum(arm.high, q0 + max_step)
    for _ in range(iters):
        pos, R = forward(model, data, arm, q)
        err = np.concatenate([target_pos - pos, rotation_error(R, target_R)])
        if np.linalg.norm(err[:3]) < IK_TOL_POS and np.linalg.norm(err[3:]) < IK_TOL_ROT:
            break
        mujoco.mj_comPos(model, data)
        mujoco.mj_jacSite(model, data, jacp, jacr, arm.site)
        J = np.vstack([jacp[:, arm.dof], jacr[:, arm.dof]])
        dq = J.T @ np.linalg.solve(J @ J.T + IK_DAMPING**2 * np.eye(6), err)
        q = np.clip(q + np.clip(dq, -0.2, 0.2), lo, hi)
    return q


def down_rotation(R: np.ndarray) -> np.ndarray:
    """The grip-site rotation (3, 3) with z (approach) straight down whose yaw is closest to ``R``'s."""
    x = R[:, 0].copy()
    x[2] = 0.0
    if np.linalg.norm(x) < 1e-6:
        x = -R[:, 1].copy()
        x[2] = 0.0
    yaw = np.arctan2(x[1], x[0])
    return rot_z(yaw - np.pi / 2) @ DOWN  # DOWN's x axis points along world +y (yaw pi/2)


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
    from tablesim.envs.tasks import _construct

    if control_mode not in CONTROLLERS:
        raise unknown("control_mode", control_mode, CONTROLLERS)
    return _construct(CONTROLLERS[control_mode], f"control_mode {control_mode!r}", kwargs)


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
