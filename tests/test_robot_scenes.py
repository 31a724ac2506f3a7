"""Properties of the Baxter-like robot (assets/robot/baxter.xml) and the base scenes (scenes/*.xml).

The kinematic reference is the published baxter_description URDF, restated below as plain numbers and
composed with numpy, independently of MuJoCo.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ROBOT_XML = ROOT / "assets" / "robot" / "baxter.xml"
TABLE_XML = ROOT / "scenes" / "table.xml"
SHELF_XML = ROOT / "scenes" / "shelf.xml"

SIDES = ("left", "right")
ARM_JOINTS = ("s0", "s1", "e0", "e1", "w0", "w1", "w2")

# baxter_description URDF: joint origins (xyz, rpy) in the parent link frame; every arm joint turns about z.
TORSO_HEIGHT = 0.93
MOUNT_XYZ = {"left": (0.024645, 0.219645, 0.118588), "right": (0.024645, -0.219645, 0.118588)}
MOUNT_YAW = {"left": 0.7854, "right": -0.7854}
HALF_PI = math.pi / 2
URDF_CHAIN = (
    ("s0", (0.055695, 0.0, 0.011038), (0.0, 0.0, 0.0)),
    ("s1", (0.069, 0.0, 0.27035), (-HALF_PI, 0.0, 0.0)),
    ("e0", (0.102, 0.0, 0.0), (HALF_PI, 0.0, HALF_PI)),
    ("e1", (0.069, 0.0, 0.26242), (-HALF_PI, -HALF_PI, 0.0)),
    ("w0", (0.10359, 0.0, 0.0), (HALF_PI, 0.0, HALF_PI)),
    ("w1", (0.01, 0.0, 0.2707), (-HALF_PI, -HALF_PI, 0.0)),
    ("w2", (0.115975, 0.0, 0.0), (HALF_PI, 0.0, HALF_PI)),
)
HAND_XYZ = (0.0, 0.0, 0.11355)
URDF_LIMITS = {
    "s0": (-1.70167993878, 1.70167993878),
    "s1": (-2.147, 1.047),
    "e0": (-3.05417993878, 3.05417993878),
    "e1": (-0.05, 2.618),
    "w0": (-3.059, 3.059),
    "w1": (-1.57079632679, 2.094),
    "w2": (-3.059, 3.059),
}
LINK_OF_JOINT = {
    "s0": "upper_shoulder",
    "s1": "lower_shoulder",
    "e0": "upper_elbow",
    "e1": "lower_elbow",
    "w0": "upper_forearm",
    "w1": "lower_forearm",
    "w2": "wrist",
}
# s0 joint to hand frame at the zero pose, from the numbers above: 1.037725 m forward, 0.19135 m up.
S0_TO_HAND_ZERO = math.hypot(
    0.069 + 0.102 + 0.26242 + 0.10359 + 0.2707 + 0.115975 + 0.11355, 0.27035 - 0.069 - 0.01
)

# head camera (the thesis camera): 640x480, fy = 429.6 px, ideal principal point
WIDTH, HEIGHT, FY, CX, CY = 640, 480, 429.6, 319.5, 239.5
IMAGE_MARGIN_PX = 10.0
TABLE_TOP_Z = 0.75
SHELF_BOARD_Z = (0.75, 1.05)
GRIP_HEIGHT = 0.04  # grip-site height above a surface for the reach tests (the pads stay clear of it)


# ----------------------------------------------------------------------------------------------- helpers
def _rot_rpy(rpy) -> np.ndarray:
    """URDF rpy (extrinsic x, y, z) -> 3x3 rotation Rz(yaw) @ Ry(pitch) @ Rx(roll)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def _tf(xyz, rpy=(0.0, 0.0, 0.0)) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = _rot_rpy(rpy)
    t[:3, 3] = xyz
    return t


def urdf_fk(side: str, q: dict[str, float]) -> dict[str, np.ndarray]:
    """World poses (4x4) of each arm link and the hand per the URDF, robot base on the floor at the origin."""
    t = _tf((0.0, 0.0, TORSO_HEIGHT)) @ _tf(MOUNT_XYZ[side], (0.0, 0.0, MOUNT_YAW[side]))
    poses = {}
    for joint, xyz, rpy in URDF_CHAIN:
        t = t @ _tf(xyz, rpy) @ _tf((0, 0, 0), (0.0, 0.0, q.get(joint, 0.0)))
        poses[LINK_OF_JOINT[joint]] = t.copy()
    poses["hand"] = t @ _tf(HAND_XYZ)
    return poses


def _load(path: Path) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(path))


def _home_data(model: mujoco.MjModel) -> mujoco.MjData:
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_forward(model, data)
    return data


def _qadr(model, name: str) -> int:
    return int(model.jnt_qposadr[model.joint(name).id])


def _robot_geoms(model) -> np.ndarray:
    root = model.body("robot").id
    return np.array([g for g in range(model.ngeom) if model.body_rootid[model.geom_bodyid[g]] == root])


def _geoms_named(model, prefix: str) -> list[int]:
    return [g for g in range(model.ngeom) if (model.geom(g).name or "").startswith(prefix)]


def _project(model, data, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixel (u, v) and depth of world points in head_camera, OpenCV convention."""
    cam = model.camera("head_camera").id
    r_world_cv = data.cam_xmat[cam].reshape(3, 3) @ np.diag([1.0, -1.0, -1.0])
    p_cv = (np.asarray(points) - data.cam_xpos[cam]) @ r_world_cv
    uv = np.stack([FY * p_cv[:, 0] / p_cv[:, 2] + CX, FY * p_cv[:, 1] / p_cv[:, 2] + CY], axis=1)
    return uv, p_cv[:, 2]


def _site_corners(model, data, site: str, inset: float = 0.0) -> np.ndarray:
    sid = model.site(site).id
    hx, hy = model.site_size[sid][:2] - inset
    xmat = data.site_xmat[sid].reshape(3, 3)
    local = np.array([[sx * hx, sy * hy, 0.0] for sx in (-1, 1) for sy in (-1, 1)])
    return data.site_xpos[sid] + local @ xmat.T


def _dls_ik(model, data, side: str, target: np.ndarray, approach: np.ndarray, closing=None, iters: int = 400):
    """Damped-least-squares IK of <side>_grip_site to a position with its z axis along ``approach``
    (and, if given, its y axis - the direction the fingers close along - along ``closing``).

    Returns (position error m, axis error rad, joint vector) of the best of three seeds, whose joint
    vector is also left in ``data.qpos``."""
    jids = [model.joint(f"{side}_{j}").id for j in ARM_JOINTS]
    qadr = model.jnt_qposadr[jids]
    dadr = model.jnt_dofadr[jids]
    lo, hi = model.jnt_range[jids, 0], model.jnt_range[jids, 1]
    sid = model.site(f"{side}_grip_site").id
    jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    best = (np.inf, np.inf, None)
    sign = 1.0 if side == "left" else -1.0
    for seed in (
        (0.0, -0.6, 0.0, 1.4, 0.0, 0.8, 0.0),
        (0.5, -0.3, 0.0, 1.0, 0.0, 0.9, 0.0),
        (-0.5, -0.8, 0.0, 1.8, 0.0, 0.6, 0.0),
    ):
        q = np.array(seed) * np.array([sign, 1, sign, 1, sign, 1, sign])
        data.qpos[qadr] = q
        for _ in range(iters):
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)
            e_pos = target - data.site_xpos[sid]
            frame = data.site_xmat[sid].reshape(3, 3)
            e_rot = np.cross(frame[:, 2], approach)
            if closing is not None:
                e_rot = e_rot + np.cross(frame[:, 1], closing)
            if np.linalg.norm(e_pos) < 5e-4 and np.linalg.norm(e_rot) < 5e-3:
                break
            mujoco.mj_jacSite(model, data, jacp, jacr, sid)
            jac = np.vstack([jacp[:, dadr], jacr[:, dadr]])
            err = np.concatenate([e_pos, e_rot])
            dq = jac.T @ np.linalg.solve(jac @ jac.T + 0.05**2 * np.eye(6), err)
            data.qpos[qadr] = np.clip(data.qpos[qadr] + np.clip(dq, -0.2, 0.2), lo, hi)
        mujoco.mj_kinematics(model, data)
        frame = data.site_xmat[sid].reshape(3, 3)
        axis_err = math.acos(np.clip(frame[:, 2] @ approach, -1.0, 1.0))
        if closing is not None:
            axis_err = max(axis_err, math.acos(np.clip(frame[:, 1] @ closing, -1.0, 1.0)))
        result = (
            float(np.linalg.norm(target - data.site_xpos[sid])),
            float(axis_err),
            data.qpos[qadr].copy(),
        )
        if result[0] + result[1] * 0.1 < best[0] + best[1] * 0.1:
            best = result
        if best[0] < 1e-3 and best[1] < 0.01:
            break
    data.qpos[qadr] = best[2]  # leave the best solution in data
    mujoco.mj_kinematics(model, data)
    return best


# ----------------------------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def robot() -> mujoco.MjModel:
    return _load(ROBOT_XML)


@pytest.fixture(scope="module")
def table() -> mujoco.MjModel:
    return _load(TABLE_XML)


@pytest.fixture(scope="module")
def shelf() -> mujoco.MjModel:
    return _load(SHELF_XML)


# ----------------------------------------------------------------------------------------------- loading
@pytest.mark.parametrize("path", [ROBOT_XML, TABLE_XML, SHELF_XML], ids=["robot", "table", "shelf"])
def test_loads_with_mjspec_and_xml_loader(path):
    from_spec = mujoco.MjSpec.from_file(str(path)).compile()
    from_xml = mujoco.MjModel.from_xml_path(str(path))
    for attr in ("nq", "nv", "nu", "nbody", "ngeom", "neq", "nkey", "ncam"):
        assert getattr(from_spec, attr) == getattr(from_xml, attr), attr
    assert from_xml.key("home").id >= 0
    assert from_xml.camera("head_camera").id >= 0


def test_scene_options(table, shelf):
    for model in (table, shelf):
        assert model.opt.timestep == pytest.approx(0.002)
        assert model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC and model.opt.impratio >= 5
        assert model.vis.global_.offwidth == 1920 and model.vis.global_.offheight == 1440
        assert model.stat.extent == pytest.approx(2.0)
        assert model.light("key_light").castshadow
        assert model.light("fill_light").id >= 0
        floor = model.geom("floor")
        rgb = model.mat_rgba[floor.matid[0]][:3] if floor.matid[0] >= 0 else floor.rgba[:3]
        assert np.ptp(rgb) < 0.02  # neutral grey


# ----------------------------------------------------------------------------------------------- joints
@pytest.mark.parametrize("side", SIDES)
def test_arm_joints_follow_urdf_names_and_limits(robot, side):
    for j in ARM_JOINTS:
        joint = robot.joint(f"{side}_{j}")
        assert joint.type[0] == mujoco.mjtJoint.mjJNT_HINGE
        assert robot.jnt_limited[joint.id]
        np.testing.assert_allclose(joint.range, URDF_LIMITS[j], atol=1e-9)
        np.testing.assert_allclose(joint.axis, (0, 0, 1))
    hinges = [
        robot.joint(i).name
        for i in range(robot.njnt)
        if robot.jnt_type[i] == mujoco.mjtJoint.mjJNT_HINGE and robot.joint(i).name.startswith(side + "_")
    ]
    assert sorted(hinges) == sorted(f"{side}_{j}" for j in ARM_JOINTS)
    head = robot.joint("head_pan")
    assert head.range[0] == pytest.approx(-1.3963) and head.range[1] == pytest.approx(1.3963)


def test_every_joint_has_a_position_actuator_with_its_range(robot):
    coupled = {
        robot.joint(int(robot.eq_obj1id[e])).name: robot.joint(int(robot.eq_obj2id[e])).name
        for e in range(robot.neq)
        if robot.eq_type[e] == mujoco.mjtEq.mjEQ_JOINT
    }
    actuated = {}
    for a in range(robot.nu):
        assert robot.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT
        kp = robot.actuator_gainprm[a, 0]
        assert kp > 0 and robot.actuator_biasprm[a, 1] == pytest.approx(-kp)  # a <position> actuator
        assert robot.actuator_ctrllimited[a] and robot.actuator_forcelimited[a]
        joint = int(robot.actuator_trnid[a, 0])
        np.testing.assert_allclose(robot.actuator_ctrlrange[a], robot.jnt_range[joint], atol=1e-12)
        actuated[robot.joint(joint).name] = robot.actuator(a).name
    for side in SIDES:
        for j in ARM_JOINTS:
            assert actuated[f"{side}_{j}"] == f"{side}_{j}"
        assert actuated[f"{side}_finger_l"] == f"{side}_gripper"
        assert coupled[f"{side}_finger_r"] == f"{side}_finger_l"
        np.testing.assert_allclose(robot.actuator(f"{side}_gripper").ctrlrange, (0.0, 0.045))
    assert actuated["head_pan"] == "head_pan"
    for i in range(robot.njnt):
        assert robot.joint(i).name in actuated or robot.joint(i).name in coupled


# ----------------------------------------------------------------------------------------------- kinematics
@pytest.mark.parametrize("side", SIDES)
def test_forward_kinematics_match_urdf(robot, side):
    data = mujoco.MjData(robot)
    rng = np.random.default_rng(7)
    for trial in range(4):
        q = {} if trial == 0 else {j: rng.uniform(*URDF_LIMITS[j]) for j in ARM_JOINTS}
        data.qpos[:] = 0.0
        for j, v in q.items():
            data.qpos[_qadr(robot, f"{side}_{j}")] = v
        mujoco.mj_kinematics(robot, data)
        for link, pose in urdf_fk(side, q).items():
            body = robot.body(f"{side}_{link}").id
            np.testing.assert_allclose(data.xpos[body], pose[:3, 3], atol=1e-6)
            np.testing.assert_allclose(data.xmat[body].reshape(3, 3), pose[:3, :3], atol=1e-6)
    # zero pose: the arm is stretched out along the mount direction
    data.qpos[:] = 0.0
    mujoco.mj_kinematics(robot, data)
    s0 = data.xpos[robot.body(f"{side}_upper_shoulder").id]
    hand = data.xpos[robot.body(f"{side}_hand").id]
    assert np.linalg.norm(hand - s0) == pytest.approx(S0_TO_HAND_ZERO, abs=1e-6)
    assert S0_TO_HAND_ZERO == pytest.approx(1.0552, abs=1e-3)
    assert data.xpos[robot.body("robot_torso").id][2] == pytest.approx(TORSO_HEIGHT)


def test_grip_site_sits_between_the_pads(robot):
    data = _home_data(robot)
    for side in SIDES:
        pads = [data.geom_xpos[robot.geom(f"{side}_finger_{f}_pad").id] for f in "lr"]
        site = robot.site(f"{side}_grip_site").id
        np.testing.assert_allclose(data.site_xpos[site], (pads[0] + pads[1]) / 2, atol=1e-9)
        hand = data.xmat[robot.body(f"{side}_hand").id].reshape(3, 3)
        np.testing.assert_allclose(data.site_xmat[site].reshape(3, 3)[:, 2], hand[:, 2], atol=1e-9)


# ----------------------------------------------------------------------------------------------- control
def test_home_pose_is_held_under_gravity(table):
    data = _home_data(table)
    home = table.key_qpos[table.key("home").id]
    arm_adr = [_qadr(table, f"{s}_{j}") for s in SIDES for j in ARM_JOINTS] + [_qadr(table, "head_pan")]
    for _ in range(int(1.0 / table.opt.timestep)):
        mujoco.mj_step(table, data)
    assert np.max(np.abs(data.qpos[arm_adr] - home[arm_adr])) < 0.01


@pytest.mark.parametrize("joint", ["left_s0", "left_s1", "left_e1", "left_w1", "right_e0", "right_w2"])
def test_position_step_is_tracked_without_oscillation(table, joint):
    data = _home_data(table)
    act = table.actuator(joint).id
    adr = _qadr(table, joint)
    lo, hi = table.jnt_range[table.joint(joint).id]
    step = 0.3 if data.qpos[adr] + 0.3 < hi else -0.3
    target = data.ctrl[act] + step
    data.ctrl[act] = target
    signed_err = []
    for _ in range(int(1.0 / table.opt.timestep)):
        mujoco.mj_step(table, data)
        signed_err.append((data.qpos[adr] - target) * np.sign(step))
    signed_err = np.array(signed_err)
    assert abs(signed_err[-1]) < 0.02
    assert abs(signed_err[int(0.6 / table.opt.timestep)]) < 0.02  # settled within ~0.5 s
    assert signed_err.max() < 0.02  # no overshoot worth the name


def _pad_gap(model, data, side: str) -> float:
    a, b = (data.geom_xpos[model.geom(f"{side}_finger_{f}_pad").id] for f in "lr")
    return float(np.linalg.norm(a - b) - 2 * model.geom(f"{side}_finger_l_pad").size[1])


@pytest.mark.parametrize("side", SIDES)
def test_gripper_opens_and_closes_symmetrically(table, side):
    data = _home_data(table)
    act = table.actuator(f"{side}_gripper").id
    gaps = {}
    for name, ctrl in (("open", 0.045), ("closed", 0.0)):
        data.ctrl[act] = ctrl
        for _ in range(300):
            mujoco.mj_step(table, data)
        gaps[name] = _pad_gap(table, data, side)
        ql, qr = data.qpos[_qadr(table, f"{side}_finger_l")], data.qpos[_qadr(table, f"{side}_finger_r")]
        assert abs(ql - qr) < 1e-3
        assert ql == pytest.approx(ctrl, abs=2e-3)
    assert gaps["open"] - gaps["closed"] > 0.06
    assert gaps["open"] > 0.085 and gaps["closed"] < 0.01


@pytest.mark.parametrize("side", SIDES)
def test_gripper_holds_a_box_against_gravity(side):
    """A 5 cm, 0.3 kg box (default contact bits, as the composer makes objects) put between the open
    pads is caught as the gripper closes and then held without slipping."""
    model0 = _load(TABLE_XML)
    grip = _home_data(model0).site(f"{side}_grip_site")
    spec = mujoco.MjSpec.from_file(str(TABLE_XML))
    body = spec.worldbody.add_body(name="probe_box", pos=grip.xpos.copy())
    body.add_freejoint()
    body.add_geom(
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.025, 0.025, 0.025],
        mass=0.3,
        quat=_mat_to_quat(grip.xmat.reshape(3, 3)),
    )
    model = spec.compile()
    data = _home_data(model)
    data.ctrl[model.actuator(f"{side}_gripper").id] = 0.0
    start = data.body("probe_box").xpos.copy()
    for _ in range(int(0.3 / model.opt.timestep)):  # closing
        mujoco.mj_step(model, data)
    caught = data.body("probe_box").xpos.copy()
    assert np.linalg.norm(caught - start) < 0.03
    for _ in range(int(1.5 / model.opt.timestep)):
        mujoco.mj_step(model, data)
    assert np.linalg.norm(data.body("probe_box").xpos - caught) < 0.003
    assert _pad_gap(model, data, side) == pytest.approx(0.05, abs=0.005)


def _mat_to_quat(mat: np.ndarray) -> np.ndarray:
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(mat).ravel())
    return quat


# ----------------------------------------------------------------------------------------------- collisions
def _collide(model, g1: int, g2: int) -> bool:
    return bool(model.geom_contype[g1] & model.geom_conaffinity[g2]) or bool(
        model.geom_contype[g2] & model.geom_conaffinity[g1]
    )


def test_collision_filters(table):
    robot_geoms = [g for g in _robot_geoms(table) if table.geom_contype[g] or table.geom_conaffinity[g]]
    assert all(table.geom_group[g] == 1 for g in _robot_geoms(table))
    table_top = table.geom("table_top").id
    obj_bits = (1, 1)  # what the composer gives objects: MuJoCo's default contype/conaffinity
    for g in robot_geoms:
        assert _collide(table, g, table_top), table.geom(g).name
        assert (table.geom_contype[g] & obj_bits[1]) or (obj_bits[0] & table.geom_conaffinity[g])
    for side in SIDES:  # no self-collision within an arm (the mount is part of the static torso)
        arm = [
            g
            for g in robot_geoms
            if table.body(table.geom_bodyid[g]).name.startswith(f"{side}_")
            and table.body(table.geom_bodyid[g]).name != f"{side}_arm_mount"
        ]
        assert len(arm) > 20
        assert not any(_collide(table, a, b) for a in arm for b in arm)
    left = table.geom("left_w2_link").id
    right = table.geom("right_w2_link").id
    assert _collide(table, left, right)  # the two arms do not pass through each other


@pytest.mark.parametrize("scene", ["table", "shelf"])
def test_home_pose_is_contact_free(scene, request):
    model = request.getfixturevalue(scene)
    data = _home_data(model)
    robot_geoms = set(_robot_geoms(model).tolist())
    touching = [
        (model.geom(c.geom[0]).name, model.geom(c.geom[1]).name, c.dist)
        for c in data.contact[: data.ncon]
        if (c.geom[0] in robot_geoms or c.geom[1] in robot_geoms) and c.dist < 0
    ]
    assert touching == []


# ----------------------------------------------------------------------------------------------- camera
def test_head_camera_intrinsics_and_mount(table):
    cam = table.camera("head_camera")
    assert table.cam_fovy[cam.id] == pytest.approx(math.degrees(2 * math.atan(240 / 429.6)), abs=1e-3)
    assert table.body(table.cam_bodyid[cam.id]).name == "head"
    data = _home_data(table)
    forward = -data.cam_xmat[cam.id].reshape(3, 3)[:, 2]
    assert forward[0] > 0.3 and forward[2] < -0.7  # looks forward and down at the table


def _assert_region_in_view(model, data, site: str):
    corners = _site_corners(model, data, site)
    uv, depth = _project(model, data, corners)
    assert np.all(depth > 0.4)  # inside the depth sensor's range
    assert np.all(uv[:, 0] > IMAGE_MARGIN_PX) and np.all(uv[:, 0] < WIDTH - 1 - IMAGE_MARGIN_PX), uv
    assert np.all(uv[:, 1] > IMAGE_MARGIN_PX) and np.all(uv[:, 1] < HEIGHT - 1 - IMAGE_MARGIN_PX), uv
    # nothing hides the region from the camera: a ray to a point 1 cm above each corner hits nothing first
    cam = model.camera("head_camera").id
    for p in corners + np.array([0.0, 0.0, 0.01]):
        vec = p - data.cam_xpos[cam]
        hit = mujoco.mj_ray(
            model, data, data.cam_xpos[cam], vec / np.linalg.norm(vec), None, 1, -1, np.zeros(1, np.int32)
        )
        assert hit < 0 or hit > np.linalg.norm(vec) - 1e-6, site


def test_table_workspace_on_top_and_in_view(table):
    data = _home_data(table)
    site = table.site("workspace")
    assert site.type[0] == mujoco.mjtGeom.mjGEOM_BOX
    assert data.site_xpos[site.id][2] == pytest.approx(TABLE_TOP_Z, abs=1e-12)
    top = table.geom("table_top").id
    assert data.geom_xpos[top][2] + table.geom_size[top][2] == pytest.approx(TABLE_TOP_Z, abs=1e-12)
    corners = _site_corners(table, data, "workspace")
    lo = data.geom_xpos[top][:2] - table.geom_size[top][:2]
    hi = data.geom_xpos[top][:2] + table.geom_size[top][:2]
    assert np.all(corners[:, :2] > lo) and np.all(corners[:, :2] < hi)
    assert data.geom_xpos[top][0] - table.geom_size[top][0] == pytest.approx(0.45, abs=0.05)  # near edge
    _assert_region_in_view(table, data, "workspace")


def test_shelf_workspaces_on_boards_and_in_view(shelf):
    data = _home_data(shelf)
    for level, z in enumerate(SHELF_BOARD_Z):
        name = f"workspace_{level}"
        assert shelf.site(name).type[0] == mujoco.mjtGeom.mjGEOM_BOX
        assert data.site_xpos[shelf.site(name).id][2] == pytest.approx(z, abs=1e-12)
        board = shelf.geom(f"shelf_board_{level}").id
        assert data.geom_xpos[board][2] + shelf.geom_size[board][2] == pytest.approx(z, abs=1e-12)
        _assert_region_in_view(shelf, data, name)


def test_home_pose_keeps_arms_out_of_the_central_view(table):
    data = _home_data(table)
    h, w = HEIGHT // 2, WIDTH // 2  # same aspect and fovy, a quarter of the pixels
    with mujoco.Renderer(table, h, w) as renderer:
        renderer.enable_segmentation_rendering()
        renderer.update_scene(data, camera="head_camera")
        seg = renderer.render()
    robot_geoms = _robot_geoms(table)
    is_robot = (seg[..., 1] == mujoco.mjtObj.mjOBJ_GEOM) & np.isin(seg[..., 0], robot_geoms)
    assert not is_robot[h // 4 : 3 * h // 4, w // 4 : 3 * w // 4].any()
    assert is_robot.mean() < 0.05


def test_an_arm_moved_over_the_workspace_appears_in_view(table):
    data = _home_data(table)
    target = data.site_xpos[table.site("workspace").id] + [0.0, 0.1, GRIP_HEIGHT]
    pos_err, _, q = _dls_ik(table, data, "left", target, np.array([0.0, 0.0, -1.0]))
    assert pos_err < 0.01
    data = _home_data(table)
    data.qpos[[_qadr(table, f"left_{j}") for j in ARM_JOINTS]] = q
    mujoco.mj_forward(table, data)
    uv, _ = _project(table, data, target[None])
    u, v = uv[0] / 2  # the check renders at half resolution
    with mujoco.Renderer(table, HEIGHT // 2, WIDTH // 2) as renderer:
        renderer.enable_segmentation_rendering()
        renderer.update_scene(data, camera="head_camera")
        seg = renderer.render()
    grip_geoms = [table.geom(f"left_finger_{f}_pad").id for f in "lr"] + [table.geom("left_gripper_palm").id]
    window = seg[int(v) - 15 : int(v) + 15, int(u) - 15 : int(u) + 15]
    assert np.isin(window[..., 0], grip_geoms).any()


# ----------------------------------------------------------------------------------------------- reach
def _reach_points(model, data, site: str, side: str, fractions, height: float = GRIP_HEIGHT) -> np.ndarray:
    """Points ``height`` above a workspace site at (fx, fy) fractions of its half-extents (fy mirrored)."""
    sid = model.site(site).id
    centre, (hx, hy) = data.site_xpos[sid], model.site_size[sid][:2]
    sign = 1.0 if side == "left" else -1.0
    return np.array([centre + [fx * hx, sign * fy * hy, height] for fx, fy in fractions])


def _penetrations(model, data, furniture_prefix: str) -> list[tuple[str, str, float]]:
    """Robot geoms that sink more than 2 mm into furniture geoms at the current qpos."""
    mujoco.mj_forward(model, data)
    robot_geoms = set(_robot_geoms(model).tolist())
    furniture = set(_geoms_named(model, furniture_prefix))
    return [
        (model.geom(c.geom[0]).name, model.geom(c.geom[1]).name, float(c.dist))
        for c in data.contact[: data.ncon]
        if c.dist < -0.002
        and (
            (c.geom[0] in robot_geoms and c.geom[1] in furniture)
            or (c.geom[1] in robot_geoms and c.geom[0] in furniture)
        )
    ]


def _assert_reaches(model, side: str, points: np.ndarray, approach, furniture_prefix: str, closing=None):
    approach = np.asarray(approach, dtype=float)
    closing = None if closing is None else np.asarray(closing, dtype=float)
    for p in points:
        data = _home_data(model)
        pos_err, axis_err, _ = _dls_ik(model, data, side, p, approach, closing)
        assert pos_err < 0.01 and axis_err < 0.02, (side, p, pos_err, axis_err)
        assert _penetrations(model, data, furniture_prefix) == [], (side, p)


DOWN = (0.0, 0.0, -1.0)
FORWARD = (1.0, 0.0, 0.0)


@pytest.mark.parametrize("side", SIDES)
def test_grip_sites_reach_the_table_workspace_pointing_down(table, side):
    points = _reach_points(
        table, _home_data(table), "workspace", side, [(0, 0), (-0.8, 0.8), (0.8, 0.5), (-0.5, -0.3)]
    )
    _assert_reaches(table, side, points, DOWN, "table_")


def test_every_part_of_the_table_workspace_is_reachable_by_an_arm(table):
    data = _home_data(table)
    grid = [(fx, fy) for fx in np.linspace(-1, 1, 5) for fy in np.linspace(-1, 1, 5)]
    unreached = []
    for p in _reach_points(table, data, "workspace", "left", grid):
        errs = [_dls_ik(table, _home_data(table), side, p, np.array(DOWN))[:2] for side in SIDES]
        if not any(e < 0.01 and a < 0.02 for e, a in errs):
            unreached.append(np.round(p, 3).tolist())
    assert unreached == []


@pytest.mark.parametrize("side", SIDES)
def test_grip_sites_reach_both_shelf_levels(shelf, side):
    data = _home_data(shelf)
    # from above: the upper board, and the front of the lower board that the upper one does not cover
    upper = _reach_points(
        shelf, data, "workspace_1", side, [(0.0, 0.0), (-0.8, 0.7), (0.8, 0.4), (0.0, -0.3)]
    )
    lower_front = _reach_points(shelf, data, "workspace_0", side, [(-0.6, 0.0), (-0.6, 0.7), (-0.6, -0.3)])
    _assert_reaches(shelf, side, upper, DOWN, "shelf_")
    _assert_reaches(shelf, side, lower_front, DOWN, "shelf_")
    # from the front, fingers closing sideways, at object mid-height: the lower board under the upper one
    lower_back = _reach_points(shelf, data, "workspace_0", side, [(0.7, 0.0), (0.7, 0.4)], height=0.06)
    _assert_reaches(shelf, side, lower_back, FORWARD, "shelf_", closing=(0.0, 1.0, 0.0))
