"""``RosFrame`` s of what tablesim makes: an env step, a rendered ``Frame`` (with a pipeline's estimates), a
dataset ``Sample``; and the robot's ``JointState`` from a MuJoCo model and data.

Stamps are simulation time: ``data.time`` of an env's scene, the replay time of a rendered stream, and
``index / hz`` for dataset images (independent scenes: the stamps only order them).
"""

from __future__ import annotations

import numpy as np

from tablesim.geometry import Camera
from tablesim.ros.messages import JointSample, PosedObject, RosFrame, estimate_objects, truth_object

HINGE, SLIDE = 3, 2  # mujoco.mjtJoint.mjJNT_HINGE / mjJNT_SLIDE: one-coordinate joints (free and ball joints skipped)


def joint_sample(model, data) -> JointSample:
    """Names, positions and velocities of every hinge and slide joint of a MuJoCo model (the robot's: the
    objects have free joints), in model order."""
    ids = [j for j in range(model.njnt) if int(model.jnt_type[j]) in (HINGE, SLIDE)]
    names = tuple(model.joint(j).name or f"joint_{j}" for j in ids)
    return JointSample(names, np.array([data.qpos[model.jnt_qposadr[j]] for j in ids], dtype=np.float64),
                       np.array([data.qvel[model.jnt_dofadr[j]] for j in ids], dtype=np.float64))


def scene_truth(scene) -> tuple[PosedObject, ...]:
    """The true poses of a ``tablesim.scene.Scene``'s objects, coloured as rendered."""
    return tuple(truth_object(o.instance_id, o.cls.name, scene.T_world_obj(o), o.rgba) for o in scene.objects)


def frame_of_env(env, obs: dict, info: dict, estimates: dict | None = None) -> RosFrame:
    """The ``RosFrame`` of a ``TableTopEnv`` observation: its rgb and depth (when the obs has them), the scene's
    camera, true object poses, joints, at ``data.time``. ``estimates``: ``{source: [Estimate, ...]}``; by default
    those of a ``PerceptionWrapper`` in ``info["perception"]`` (source ``pipeline``)."""
    base = env.unwrapped
    scene = base.scene
    if estimates is None:
        perceived = info.get("perception", {}).get("estimates") if isinstance(info, dict) else None
        estimates = {"pipeline": perceived} if perceived is not None else {}
    return RosFrame(float(scene.data.time), scene.camera(), obs.get("rgb"), obs.get("depth"),
                    scene_truth(scene) + _estimates(estimates), joint_sample(scene.model, scene.data))


def frame_of_render(t: float, frame, scene=None, estimates: dict | None = None) -> RosFrame:
    """The ``RosFrame`` of a rendered ``tablesim.frame.Frame`` at time ``t`` s: its images, camera and object
    truth, the scene's joints when ``scene`` is given, and ``estimates`` (``{source: [Estimate, ...]}``)."""
    truth = tuple(truth_object(o.instance_id, o.label, o.T_world_obj, o.rgba) for o in frame.objects)
    joints = joint_sample(scene.model, scene.data) if scene is not None else None
    return RosFrame(float(t), frame.camera, frame.rgb, frame.depth, truth + _estimates(estimates or {}), joints)


def frame_of_sample(sample, t: float) -> RosFrame:
    """The ``RosFrame`` of a dataset ``Sample`` at stamp ``t`` s: rgb, depth, camera, true poses
    (``T_world_cam @ T_cam_obj``, coloured by the annotated hue)."""
    cam: Camera = sample.camera
    truth = tuple(truth_object(g.instance_id, g.label, cam.T_world_cam @ g.T_cam_obj, hue=g.hue) for g in sample.gts)
    return RosFrame(float(t), cam, sample.rgb, sample.depth, truth, None)


def _estimates(estimates: dict) -> tuple[PosedObject, ...]:
    return tuple(o for source, est in estimates.items() for o in estimate_objects(est, source))
