"""Arm kinematics on a compiled scene model: joint/actuator/site indices of an arm, forward kinematics of the
grip site, and damped least-squares inverse kinematics on MuJoCo's site Jacobian within the joint ranges.

Used by the scene composer (arms reaching over the board as background) and by the environment's controllers.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from tablesim.errors import AssetError
from tablesim.geometry import rot_z

ARM_JOINTS = tuple(f"{side}_{j}" for side in ("left", "right") for j in ("s0", "s1", "e0", "e1", "w0", "w1", "w2"))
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
