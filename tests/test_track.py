"""Trackers: they hold objects at rest, follow moving ones, recover a known offset, and mark tracks lost
(never raise) on frames without depth or objects out of view."""

import numpy as np
import pytest

from tablesim import metrics
from tablesim.catalog import load_catalog
from tablesim.errors import ConfigError
from tablesim.perception import stages
from tablesim.perception.track import GaussianTracker, ParticleTracker, exp_so3, log_so3, mean_rotation
from tablesim.perception.types import PoseEstimate

CATALOG = load_catalog()
CAMERA = {"width": 320, "height": 240, "fy": 214.8}  # the trackers need more pixels than the 160x120 tests


@pytest.fixture(scope="module")
def renderer():
    from tablesim.render import Renderer

    r = Renderer(CAMERA["width"], CAMERA["height"])
    yield r
    r.close()


def _scene(seed: int, **overrides):
    from tablesim.presets import load_preset
    from tablesim.scene import sample_scene
    from tablesim.seeding import sample_rng

    return sample_scene(load_preset("thesis", camera=dict(CAMERA), **overrides), sample_rng(seed, 0))


@pytest.fixture(scope="module")
def thesis_scene():
    return _scene(1, num_objects=7, exact=True)


def _adds(T_est, obj) -> float:
    pts = CATALOG.get(obj.label).model_points
    return metrics.adds(T_est[:3, :3], T_est[:3, 3], obj.T_cam_obj[:3, :3], obj.T_cam_obj[:3, 3], pts)


def _perturbed(frame, rng, pos=0.005, rot=0.05):
    out = []
    for o in frame.objects:
        if o.px_count_visib < 30:
            continue
        T = o.T_cam_obj.copy()
        T[:3, 3] += rng.normal(0, pos, 3)
        T[:3, :3] = exp_so3(rng.normal(0, rot, 3))[0] @ T[:3, :3]
        out.append(PoseEstimate(o.label, o.category_id, T, 1.0, o.instance_id))
    return out


def _by_instance(frame, estimates, tracks):
    return [(frame.object(e.detection), t) for e, t in zip(estimates, tracks)]


def test_so3_helpers_round_trip():
    rng = np.random.default_rng(0)
    w = rng.normal(0, 1.0, (50, 3))
    w[0] = 0.0
    w[1] = [np.pi - 1e-9, 0, 0]
    R = exp_so3(w)
    assert np.allclose(R @ R.transpose(0, 2, 1), np.eye(3), atol=1e-9)
    assert np.allclose(exp_so3(log_so3(R)), R, atol=1e-6)
    assert np.allclose(mean_rotation(np.repeat(R[2:3], 4, 0), np.full(4, 0.25)), R[2])
    # the mean of two rotations about one axis is the half-way rotation
    half = mean_rotation(exp_so3([[0, 0, 0.2], [0, 0, 0.6]]), np.array([0.5, 0.5]))
    assert np.allclose(half, exp_so3([[0, 0, 0.4]])[0], atol=1e-9)


@pytest.mark.parametrize("name", stages.names("tracker"))
def test_objects_at_rest_stay_tracked_and_offsets_shrink(name, thesis_scene, renderer):
    frame = renderer.render(thesis_scene, amodal=False)
    ests = _perturbed(frame, np.random.default_rng(3))
    tr = stages.build("tracker", name, seed=1)
    tracks = tr.initialize(ests, frame.camera, frame.depth)
    before = [_adds(t.T_cam_obj, o) for o, t in _by_instance(frame, ests, tracks)]
    for _ in range(10):
        tracks = tr.update(frame.depth, frame.camera, 0.1)
    after = [_adds(t.T_cam_obj, o) for o, t in _by_instance(frame, ests, tracks)]
    assert len(tracks) == len(ests) >= 4
    assert all(t.status == "tracking" for t in tracks)
    # one hard case may drift (a hollow brick seen from below): every other object stays within 1 cm
    assert sorted(after)[-2] < 0.01 and np.median(after) < 0.005, (before, after)


@pytest.mark.parametrize("name", stages.names("tracker"))
def test_a_known_shift_is_recovered(name, thesis_scene, renderer):
    """An object starts 8 mm off along the table: the tracker pulls it back to the truth."""
    frame = renderer.render(thesis_scene, amodal=False)
    for label in ("cube", "teapot", "jug"):
        obj = next(o for o in frame.objects if o.label == label)
        T = obj.T_cam_obj.copy()
        T[:3, 3] += frame.camera.T_cam_world[:3, :3] @ np.array([0.008, 0.0, 0.0])
        tr = stages.build("tracker", name, seed=2)
        tr.initialize([PoseEstimate(obj.label, obj.category_id, T, 1.0, obj.instance_id)], frame.camera)
        errs = []
        for _ in range(15):
            (track,) = tr.update(frame.depth, frame.camera, 0.1)
            errs.append(np.linalg.norm(track.T_cam_obj[:3, 3] - obj.T_cam_obj[:3, 3]))
        assert np.mean(errs[-5:]) < 0.004, (label, errs)


@pytest.fixture(scope="module")
def moving(renderer):
    """21 frames (2 s at 10 Hz) of 4 objects sliding and turning (up to 0.1 m/s, 0.5 rad/s)."""
    from tablesim.eval.replay import moving_frames

    scene = _scene(5, num_objects=4, exact=True, random_arms=False, arm_in_view=0.0)
    return [f for _, f in moving_frames(scene, renderer, np.random.default_rng(0), hz=10, seconds=2.0,
                                        max_speed=0.1, max_rate=0.5)]


def _follow(tracker, frames):
    """(frames - 1, objects) ADD-S (m) and scores (0 once lost) of ``tracker`` started near the first frame's
    truth and updated on the rest."""
    ests = _perturbed(frames[0], np.random.default_rng(1), 0.002, 0.02)
    tracker.initialize(ests, frames[0].camera, frames[0].depth)
    errors, scores = [], []
    for frame in frames[1:]:
        tracks = tracker.update(frame.depth, frame.camera, 0.1)
        errors.append([_adds(t.T_cam_obj, o) for o, t in _by_instance(frame, ests, tracks)])
        scores.append([t.score if t.status == "tracking" else 0.0 for t in tracks])
    return np.array(errors), np.array(scores)


@pytest.mark.parametrize("name", stages.names("tracker"))
def test_moving_objects_are_followed_or_flagged(name, moving):
    """Objects slide and turn while an arm sweeps through the view: most are followed, and a track that is off
    by more than 3 cm never claims a good score (it is flagged, for the pipeline to re-detect)."""
    errors, scores = _follow(stages.build("tracker", name, seed=0), moving)
    assert errors.shape[1] >= 3
    assert np.median(errors) < 0.01
    assert (scores[errors > 0.03] < 0.5).all(), (errors[-1], scores[-1])


@pytest.mark.parametrize("seed", [0, 1])
def test_the_per_frame_refinement_follows_moving_objects_closer_than_the_particles_alone(seed, moving):
    """The particle tracker's Gauss-Newton refinement of its mean (on by default) against the same filter
    without it, same seed and frames: the typical error (median over frames and objects) drops by more than
    15 % (measured: 24 % and 39 %), and the refined tracker still flags what it loses."""
    plain, _ = _follow(ParticleTracker(seed=seed, refine_iterations=0), moving)
    refined, scores = _follow(ParticleTracker(seed=seed), moving)
    assert np.median(refined) < 0.85 * np.median(plain), (np.median(refined), np.median(plain))
    assert np.median(refined) < 0.0025
    assert (scores[refined > 0.03] < 0.5).all()


def test_no_depth_and_objects_out_of_view_are_lost_not_raised(thesis_scene, renderer):
    frame = renderer.render(thesis_scene, amodal=False)
    ests = _perturbed(frame, np.random.default_rng(0), 0.0, 0.0)
    for name in stages.names("tracker"):
        tr = stages.build("tracker", name)
        tr.initialize(ests, frame.camera, frame.depth)
        assert all(t.status == "lost" and t.score == 0 for t in tr.update(None, frame.camera))
        tr.initialize(ests, frame.camera, frame.depth)
        assert all(t.status == "lost" for t in tr.update(np.zeros_like(frame.depth), frame.camera))
        tr.initialize(ests, frame.camera, frame.depth)
        assert all(t.status == "lost" for t in tr.update(np.full_like(frame.depth, np.nan), frame.camera))
        # an object 3 m to the side is outside the image: no support, lost
        far = ests[0].T_cam_obj.copy()
        far[:3, 3] += [3.0, 0.0, 0.0]
        tr.initialize([PoseEstimate(ests[0].label, ests[0].category_id, far, 1.0, 0)], frame.camera)
        (t,) = tr.update(frame.depth, frame.camera)
        assert t.status == "lost" and t.score == 0.0



@pytest.mark.parametrize("name", stages.names("tracker"))
def test_an_occluded_object_is_held_then_lost(name, thesis_scene, renderer):
    """An object whose pixels show no depth (an occluder nearer than the sensor's near plane) is held where it
    was, "tracking" with score 0, for ``hold_frames`` frames, then lost; the other objects are tracked on."""
    from tablesim.perception.track import TrackerConfig

    frame = renderer.render(thesis_scene, amodal=True)
    ests = _perturbed(frame, np.random.default_rng(0), 0.0, 0.0)
    hidden = frame.amodal_mask(ests[0].detection)
    rows, cols = np.nonzero(hidden)
    depth = frame.depth.copy()
    depth[rows.min() - 3:rows.max() + 4, cols.min() - 3:cols.max() + 4] = 0.0
    tr = {"particle": ParticleTracker, "gaussian": GaussianTracker}[name](TrackerConfig(hold_frames=4), seed=0)
    tr.initialize(ests, frame.camera, frame.depth)
    tr.update(frame.depth, frame.camera)
    start = tr.tracks[0].T_world_obj.copy()
    for _ in range(4):
        first, *rest = tr.update(depth, frame.camera)
        assert first.status == "tracking" and first.score == 0.0 and np.array_equal(first.T_world_obj, start)
    assert tr.update(depth, frame.camera)[0].status == "lost"
    assert sum(t.status == "tracking" for t in tr.tracks[1:]) >= len(ests) - 2

def test_same_seed_same_tracks_and_bad_input(thesis_scene, renderer):
    frame = renderer.render(thesis_scene, amodal=False)
    ests = _perturbed(frame, np.random.default_rng(0))
    runs = []
    for _ in range(2):
        tr = stages.build("tracker", "particle", seed=7)
        tr.initialize(ests, frame.camera)
        runs.append([t.T_world_obj for t in tr.update(frame.depth, frame.camera)])
    assert all(np.array_equal(a, b) for a, b in zip(*runs))
    with pytest.raises(ConfigError, match="tracker"):
        stages.build("tracker", "kalman")
    with pytest.raises(ConfigError, match="depth image of the camera's shape"):
        GaussianTracker().update(np.zeros((3, 3), np.float32), frame.camera)
    with pytest.raises(ConfigError, match="expected refine_iterations >= 0, found -1"):
        ParticleTracker(refine_iterations=-1)
    with pytest.raises(ConfigError, match="dt"):
        GaussianTracker().update(frame.depth, frame.camera, dt=0.0)
    with pytest.raises(ConfigError, match="class"):
        GaussianTracker().initialize([PoseEstimate("mug", 99, np.eye(4), 1.0, 0)], frame.camera)


def test_model_outlines_match_the_rendered_silhouettes(thesis_scene, renderer):
    from tablesim.viz import model_silhouette

    frame = renderer.render(thesis_scene, amodal=True)
    for o in frame.objects:
        sil = model_silhouette(CATALOG.get(o.label).model_points, o.T_cam_obj, frame.camera.K, frame.shape)
        amodal = frame.amodal_mask(o.instance_id)
        assert (sil & amodal).sum() / (sil | amodal).sum() > 0.75, o.label


def test_track_demo_writes_an_animated_gif(tmp_path):
    from PIL import Image

    from tablesim.eval.track_demo import run_track_demo

    out = run_track_demo(tmp_path / "track.gif", ("particle", "gaussian"), seconds=0.3, width=160, height=120)
    im = Image.open(out["path"])
    assert im.n_frames == out["frames"] == 4 and im.size == (320, 120)
    with pytest.raises(ConfigError, match="expected an output path ending in .gif or .mp4, found 'track.webm'"):
        run_track_demo(tmp_path / "track.webm")


def test_track_demo_writes_an_mp4_that_opencv_reads(tmp_path):
    import cv2

    from tablesim.eval.track_demo import run_track_demo

    out = run_track_demo(tmp_path / "track.mp4", ("particle",), seconds=0.2, width=160, height=120)
    video = cv2.VideoCapture(out["path"])
    assert video.get(cv2.CAP_PROP_FRAME_COUNT) == out["frames"] == 3
    ok, frame = video.read()
    assert ok and frame.shape == (120, 160, 3)
    video.release()


def test_a_brick_whose_depth_vanishes_is_not_followed_into_the_table(renderer):
    """The flat-brick drift: a flat ``lego_toy`` seen from above, its top face level with the table once sunk by
    its height, fits the table's depth. Its pixels turn to table (the brick taken away): with the support
    constraint (``TrackerConfig.support_margin``, on by default) the track's lowest point stays within the
    margin of where it started and the track is flagged lost; turned off, the same track sinks 3 cm into the
    table scoring high (measured: -32 to -52 mm, score about 0.8, seeds 1-9)."""
    import mujoco

    from tablesim.perception.track import TrackerConfig

    scene = _scene(1, num_objects=4, exact=True, random_arms=False, arm_in_view=0.0)
    frame = renderer.render(scene, amodal=False)
    ests = [PoseEstimate(o.label, o.category_id, o.T_cam_obj, 1.0, o.instance_id) for o in frame.objects]
    k = [e.label for e in ests].index("lego_toy")
    brick = next(o for o in scene.objects if o.instance_id == ests[k].detection)
    scene.data.qpos[brick.qpos_adr + 2] -= 0.5  # under the table: its pixels show the table
    mujoco.mj_forward(scene.model, scene.data)
    gone = renderer.render(scene, amodal=False)
    pts = CATALOG.get("lego_toy").model_points

    def lowest(T):
        return (pts @ T[:3, :3].T + T[:3, 3])[:, 2].min()

    for margin in (0.01, None):
        tr = ParticleTracker(TrackerConfig(support_margin=margin), seed=0)
        tr.initialize(ests, frame.camera, frame.depth)
        start = lowest(tr.tracks[k].T_world_obj)
        for _ in range(10):
            t = tr.update(gone.depth, gone.camera, 0.1)[k]
        if margin is not None:
            assert lowest(t.T_world_obj) > start - margin - 1e-3 and t.status == "lost", (lowest(t.T_world_obj) - start)
        else:
            assert lowest(t.T_world_obj) < start - 0.025 and t.score > 0.5, (lowest(t.T_world_obj) - start, t.score)


def test_the_support_floor_is_left_out_where_the_world_has_no_up():
    """A camera whose world frame is its own (``world_up`` False: a ROS camera without tf, a foreign BOP set)
    gives no floor, so an object moving towards the camera (its world -z there) is never held back; a posed
    camera of a tablesim scene gives one."""
    from dataclasses import replace

    from tablesim.geometry import Camera, CameraIntrinsics
    from tablesim.perception.track import ParticleTracker
    from tablesim.perception.types import PoseEstimate
    from tablesim.ros.messages import camera_of_info

    T = np.eye(4)
    T[:3, 3] = [0.0, 0.0, 0.8]
    est = PoseEstimate("cube", CATALOG.get("cube").category_id, T, 1.0, 0)
    intr = CameraIntrinsics(160, 120, 107.4, 107.4, 79.5, 59.5)
    posed = Camera(intr, np.eye(4))
    floors = {}
    for name, camera in {"posed": posed, "own frame": replace(posed, world_up=False)}.items():
        tracker = ParticleTracker(seed=0)
        track = tracker.add(est, camera)
        floors[name] = tracker._state[track.track_id].floor
    assert np.isfinite(floors["posed"]) and floors["own frame"] == -np.inf
    info = {"width": 160, "height": 120, "k": list(intr.K.ravel()), "d": [0.0] * 5, "distortion_model": "plumb_bob"}
    assert not camera_of_info(info).world_up and camera_of_info(info, T_world_cam=np.eye(4)).world_up
