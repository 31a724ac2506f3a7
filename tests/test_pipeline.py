"""The perception pipeline (segment -> refine -> pose -> track, with re-detection) and the env wrapper that runs it."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import tablesim.envs
import tablesim.perception
from tablesim import metrics
from tablesim.catalog import load_catalog
from tablesim.envs.perception_wrapper import PerceivedPolicy, PerceptionWrapper, perceived_info
from tablesim.envs.policies import ScriptedGraspPolicy
from tablesim.envs.tabletop import TableTopEnv
from tablesim.errors import ConfigError
from tablesim.geometry import make_pose
from tablesim.perception.pipeline import Pipeline, truth_of
from tablesim.perception.pose import MeshPose
from tablesim.perception.types import Observation, PoseEstimate

CAT = load_catalog()
MIN_PIXELS = 60  # objects with at least this many visible pixels at 160x120 must be tracked


@pytest.fixture(scope="module")
def frame(renderer, thesis_scene):
    return renderer.render(thesis_scene, amodal=False)


@pytest.fixture(scope="module")
def mesh_pose():
    pose = MeshPose(catalog=CAT)
    pose.warmup()
    return pose


def make_pipeline(mesh_pose, **kwargs) -> Pipeline:
    return Pipeline(**{"segmenter": "gt", "refiner": None, "pose": mesh_pose, "tracker": "particle",
                       "catalog": CAT, **kwargs})


def errors(estimates, frame) -> np.ndarray:
    """ADD-S (m) of each estimate against the true object of its class nearest to it."""
    out = []
    for e in estimates:
        o = min((o for o in frame.objects if o.label == e.label),
                key=lambda o: np.linalg.norm(o.T_world_obj[:3, 3] - e.T_world_obj[:3, 3]))
        T, G = e.T_world_obj, o.T_world_obj
        out.append(metrics.adds(T[:3, :3], T[:3, 3], G[:3, :3], G[:3, 3], CAT.get(o.label).model_points))
    return np.array(out)


def corrupt(pipeline, frame, track_id: int, shift_world) -> None:
    """Restart a track at its pose moved by ``shift_world`` (m, world frame)."""
    t = next(t for t in pipeline.tracker.tracks if t.track_id == track_id)
    T = frame.camera.T_cam_world @ make_pose(None, shift_world) @ t.T_world_obj
    pipeline.tracker.add(PoseEstimate(t.label, t.category_id, T, 1.0, 0), frame.camera, track_id=track_id)


# ----------------------------------------------------------------------------------------------- pipeline
def test_static_scene_tracks_every_object_under_2cm(frame, mesh_pose):
    p = make_pipeline(mesh_pose)
    est = p.initialize(frame)
    big = sorted(o.label for o in frame.objects if o.px_count_visib >= MIN_PIXELS)
    assert set(big) <= {e.label for e in est} and len(est) <= len(frame.objects)
    assert [e.track_id for e in est] == list(range(1, len(est) + 1))
    assert p.last_info["detected"] and p.last_info["new_tracks"] == len(est)
    for _ in range(5):
        est = p.update(frame, dt=0.1)
        assert all(e.status == "tracking" for e in est)
        assert errors(est, frame).max() < 0.02
        assert not p.last_info["detected"] and p.last_info["reinitialized"] == 0
    t = p.last_info["timings"]
    assert set(t) == {"segment", "refine", "pose", "track", "total"} and t["track"] > 0 and t["pose"] == 0
    e = est[0]
    assert e.T_world_obj.shape == (4, 4) and np.allclose(frame.camera.T_world_cam @ e.T_cam_obj, e.T_world_obj)


@pytest.mark.parametrize("reinit", [True, False])
def test_a_corrupted_track_is_reinitialized_only_when_asked(frame, mesh_pose, reinit):
    p = make_pipeline(mesh_pose, reinit=reinit)
    p.initialize(frame)
    corrupt(p, frame, 1, [0.0, 0.0, 0.10])  # 10 cm up in the air: no depth agrees, lost at once
    for _ in range(1 if reinit else 3):
        est = {e.track_id: e for e in p.update(frame)}
    e = est[1]
    err = errors([e], frame)[0]
    if reinit:
        assert e.status == "reinitialized" and err < 0.02 and e.score > p.reinit_score
        assert p.last_info["detected"] and p.last_info["reinitialized"] == 1
        assert len(est) == len(p.tracker.tracks) and p.last_info["new_tracks"] == 0  # no duplicate track
        assert p.update(frame)[0].status == "tracking"
    else:
        assert e.status == "lost" and err > 0.03
        assert p.last_info["reinitialized_total"] == 0 and not p.last_info["detected"]
    assert errors([x for k, x in est.items() if k != 1], frame).max() < 0.02


def test_a_low_scoring_track_is_reinitialized(frame, mesh_pose):
    p = make_pipeline(mesh_pose)
    p.initialize(frame)
    corrupt(p, frame, 1, [0.10, 0.0, 0.0])  # 10 cm aside: still tracked, but with little support
    statuses = [{e.track_id: e for e in p.update(frame)}[1].status for _ in range(3)]
    assert "reinitialized" in statuses and "lost" not in statuses
    assert errors(p.estimates, frame).max() < 0.02


def test_a_lost_track_takes_its_detection_however_far(frame, mesh_pose):
    p = make_pipeline(mesh_pose)
    p.initialize(frame)
    n = len(p.estimates)
    corrupt(p, frame, 1, [3.0, 0.0, 0.0])  # out of the image: no support, lost at once
    est = {e.track_id: e for e in p.update(frame)}
    assert est[1].status == "reinitialized" and errors([est[1]], frame)[0] < 0.02
    assert len(est) == n


@pytest.mark.parametrize("bad", ["none", "zeros", "nan", "shape"])
def test_bad_frames_give_lost_estimates_and_the_next_good_frame_recovers(frame, mesh_pose, bad):
    p = make_pipeline(mesh_pose)
    n = len(p.initialize(frame))
    depth = {"none": None, "zeros": np.zeros_like(frame.depth), "nan": np.full_like(frame.depth, np.nan),
             "shape": np.ones((7, 9), np.float32)}[bad]
    est = p.update(Observation(frame.rgb, depth, frame.camera))
    assert len(est) == n and all(e.status == "lost" for e in est)
    assert not p.last_info["frame_ok"] and not p.last_info["detected"]
    est = p.update(frame)
    assert len(est) == n and all(e.status == "reinitialized" for e in est)
    assert errors(est, frame).max() < 0.02
    assert all(e.status == "tracking" for e in p.update(frame))


def test_initializing_on_a_bad_frame_detects_on_the_next(frame, mesh_pose):
    p = make_pipeline(mesh_pose, reinit=False)
    assert p.initialize(Observation(None, None, frame.camera)) == []
    est = p.update(frame)
    assert est and p.last_info["new_tracks"] == len(est) and errors(est, frame).max() < 0.02


def test_observation_with_truth_equals_the_frame(frame, mesh_pose):
    a = make_pipeline(mesh_pose).initialize(frame)
    obs = Observation(frame.rgb, frame.depth, frame.camera, truth_of(frame))
    assert make_pipeline(mesh_pose).initialize(obs) == a
    with pytest.raises(ConfigError, match="ground truth"):
        make_pipeline(mesh_pose).initialize(Observation(frame.rgb, frame.depth, frame.camera))


def test_max_objects_caps_the_tracks(frame, mesh_pose):
    p = make_pipeline(mesh_pose, max_objects=2)
    assert len(p.initialize(frame)) == 2
    corrupt(p, frame, 1, [3.0, 0.0, 0.0])
    assert len(p.update(frame)) == 2


def test_without_a_tracker_every_update_detects(frame, mesh_pose):
    p = make_pipeline(mesh_pose, tracker=None)
    est = p.initialize(frame)
    assert est and errors([e for e in est if e.status == "tracking"], frame).max() < 0.02
    est = p.update(frame)
    assert p.last_info["detected"] and p.last_info["timings"]["pose"] > 0
    assert all(e.status == "lost" for e in p.update(Observation(frame.rgb, None, frame.camera)))
    est = Pipeline("gt", None, "mask", None, catalog=CAT).update(frame)  # update first = initialize
    assert est and not any(e.has_rotation for e in est)


@pytest.mark.parametrize("kwargs, match", [
    ({"segmenter": "nope"}, "segmenter"),
    ({"refiner": "canny"}, "refiner"),
    ({"pose": "icp"}, "pose estimator"),
    ({"tracker": "kalman"}, "tracker"),
    ({"tracker": object()}, "tracker"),
    ({"tracker": "particle"}, "6D"),  # the mask pose has no rotation to track
    ({"max_objects": 0}, "max_objects"),
])
def test_bad_stages_raise_config_errors(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        Pipeline(**{"segmenter": "gt", "refiner": None, "pose": "mask", "tracker": None, "catalog": CAT, **kwargs})


def test_exports():
    assert tablesim.perception.Pipeline is Pipeline
    assert tablesim.envs.PerceptionWrapper is PerceptionWrapper


# ----------------------------------------------------------------------------------------------- wrapper
@pytest.fixture(scope="module")
def wrapped(mesh_pose):
    base = TableTopEnv(width=160, height=120, num_objects=3, obs_mode="rgbd_seg", control_mode="ee_delta",
                       task="pick")
    env = PerceptionWrapper(base, make_pipeline(mesh_pose))
    yield env
    env.close()


def test_check_env_passes_on_the_wrapped_env(wrapped):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(wrapped, skip_render_check=True)
    msgs = [str(w.message) for w in caught if "gymnasium" in w.filename]
    assert [m for m in msgs if "different from the unwrapped" not in m] == []


def test_wrapped_observation_matches_the_objects(wrapped):
    obs, info = wrapped.reset(seed=3)
    n = wrapped.max_objects
    assert obs["estimated_poses"].shape == (n, 7) and obs["estimated_poses"].dtype == np.float32
    assert obs["estimated_valid"].dtype == np.uint8 and obs["estimated_category"].dtype == np.int64
    assert wrapped.observation_space.contains(obs)
    objs, frame = info["objects"], wrapped.unwrapped.frame
    seen = [o.category_id for o in frame.objects if o.px_count_visib >= MIN_PIXELS]
    valid = obs["estimated_valid"].astype(bool)
    assert set(seen) <= set(obs["estimated_category"][valid]) <= set(objs["category_id"][: objs["num_objects"]])
    assert (obs["estimated_category"][~valid] == 0).all()
    for row, c in zip(obs["estimated_poses"][valid], obs["estimated_category"][valid]):
        k = np.flatnonzero(objs["category_id"] == c)
        assert np.linalg.norm(objs["T_world_obj"][k, :3, 3] - row[:3], axis=1).min() < 0.03
    p = info["perception"]
    assert len(p["estimates"]) == valid.sum() and set(p["timings"]) >= {"pose", "track"}
    obs, _, _, _, info = wrapped.step(np.zeros(wrapped.action_space.shape, np.float32))
    assert wrapped.observation_space.contains(obs) and "reinitialized" in info["perception"]


def test_perceived_info_replaces_the_poses(wrapped):
    obs, info = wrapped.reset(seed=3)
    pi = perceived_info(info, obs)
    objs, got = info["objects"], pi["objects"]
    m = got["perceived"]
    assert m.sum() == obs["estimated_valid"].sum() and not m[objs["num_objects"]:].any()
    assert np.linalg.norm(got["T_world_obj"][m, :3, 3] - objs["T_world_obj"][m, :3, 3], axis=1).max() < 0.03
    assert not np.allclose(got["T_world_obj"][m], objs["T_world_obj"][m])  # perceived, not copied
    assert (got["T_world_obj"][~m] == 0).all() and objs["T_world_obj"] is not got["T_world_obj"]
    assert np.allclose(info["T_world_cam"] @ got["T_cam_obj"][m], got["T_world_obj"][m])
    # from the observation arrays alone (float32 poses) the same rows come out
    alone = perceived_info({k: v for k, v in info.items() if k != "perception"}, obs)["objects"]
    assert np.allclose(alone["T_world_obj"], got["T_world_obj"], atol=1e-5)


def test_scripted_policy_runs_on_perceived_poses(wrapped):
    policy = PerceivedPolicy(ScriptedGraspPolicy(CAT))
    obs, info = wrapped.reset(seed=0)
    policy.reset()
    for _ in range(3):
        obs, _, _, _, info = wrapped.step(policy(obs, info))
    assert policy.policy.grasp_pos is not None and wrapped.observation_space.contains(obs)


def test_the_wrapper_needs_image_observations(mesh_pose):
    env = TableTopEnv(width=64, height=48, obs_mode="state")
    with pytest.raises(ConfigError, match="obs_mode"):
        PerceptionWrapper(env, make_pipeline(mesh_pose))
    env.close()


def test_run_stages_gives_detections_poses_and_times(frame, mesh_pose):
    p = Pipeline("degraded", "don", None, None, catalog=CAT)
    assert p.pose is None
    a = p.run_stages(frame, rng=np.random.default_rng(4), poses={"mesh": mesh_pose})
    b = p.run_stages(frame, rng=np.random.default_rng(4), poses={"mesh": mesh_pose})
    assert a.detections and len(a.poses["mesh"]) == len(a.detections)
    assert [d.mask.sum() for d in a.detections] == [d.mask.sum() for d in b.detections]  # the rng given is used
    assert list(a.times) == ["segment", "refine", "mesh"] and a.times["refine"] > 0
    assert p.run_stages(frame).poses == {}  # no pose stage of its own
    assert p.initialize(frame) == []
