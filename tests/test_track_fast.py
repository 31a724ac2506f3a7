"""The trackers' fast paths agree with the reference computations they replace (projection, hypothesis
log-likelihood, self-occlusion, point-to-plane terms, one-vector rotation) on real frames with several tracks
occluding one another."""

import numpy as np
import pytest

from tablesim.perception import track as T
from tablesim.perception.types import PoseEstimate

CAMERA = {"width": 320, "height": 240, "fy": 214.8}


@pytest.fixture(scope="module")
def frames():
    from tablesim.eval.replay import moving_frames
    from tablesim.presets import load_preset
    from tablesim.render import Renderer
    from tablesim.scene import sample_scene
    from tablesim.seeding import sample_rng

    scene = sample_scene(load_preset("thesis", camera=dict(CAMERA), num_objects=7, exact=True), sample_rng(4, 0))
    r = Renderer(CAMERA["width"], CAMERA["height"])
    out = [f for _, f in moving_frames(scene, r, np.random.default_rng(0), hz=10, seconds=0.5)]
    r.close()
    return out


@pytest.fixture(scope="module")
def cases(frames):
    """Per track of a particle tracker run for a few frames: (view, class points, predicted particles, others)
    of the next frame, as ``update`` builds them."""
    tr = T.ParticleTracker(seed=0)
    first = frames[0]
    tr.initialize([PoseEstimate(o.label, o.category_id, o.T_cam_obj, 1.0, o.instance_id) for o in first.objects],
                  first.camera, first.depth)
    for f in frames[1:-1]:
        tr.update(f.depth, f.camera, 0.1)
    view = T._as_view(frames[-1].depth, frames[-1].camera)
    active = [t for t in tr.tracks if t.status == "tracking"]
    predicted = {t.track_id: tr._predict(tr._state[t.track_id], 0.1) for t in active}
    occluders = tr._occluders(view, active, predicted)
    assert len(active) >= 5
    out = [(view, tr.points(t.label), predicted[t.track_id], T._OtherTracks(occluders, i), tr.config)
           for i, t in enumerate(active)]
    return out + [(view, pts, s, _observed_surface_occluder(view, tr.config), cfg) for _, pts, s, _, cfg in out]


def _observed_surface_occluder(view, cfg):
    """"Every other track" as a surface at the observed depth on every other band of 8 coarse columns (these
    scenes' objects hardly hide one another), so the occluder test claims some points and not others."""
    s = cfg.zbuffer_stride
    coarse = view.depth[::s, ::s].astype(float)
    coarse[coarse == 0] = np.inf
    coarse[:, (np.arange(coarse.shape[1]) // 8) % 2 == 1] = np.inf
    occluders = T._Occluders([(coarse, (0, coarse.shape[0], 0, coarse.shape[1]))], coarse.shape)
    return T._OtherTracks(occluders, -1)


def _reference_loglik(pr, cfg):
    return T._point_loglik(pr, cfg).sum(1) * cfg.effective_points / np.maximum(pr.facing.sum(1), 1)


def test_fast_projection_and_likelihood_match_the_reference(cases):
    hidden = kept = 0
    for view, pts, s, others, cfg in cases:
        sub = T._seen_subset(view, pts, s.prior, cfg)
        for R, t, vis in ((s.R, s.t, None), (s.R[:1], s.t[:1], T._self_visible(view, sub, s.prior, cfg))):
            ref = T._project(view, sub, R, t, cfg, others, vis)
            fast = T._project_fast(view, sub, R, t, cfg, others, vis)
            for name in ("facing", "expected", "measured", "u", "v"):
                assert np.array_equal(getattr(fast, name), getattr(ref, name)), name
            for name in ("z_pred", "z_obs", "p_cam", "n_cam"):
                assert np.allclose(getattr(fast, name), getattr(ref, name), rtol=0, atol=1e-12), name
            assert np.allclose(T._hypothesis_loglik(fast, cfg), _reference_loglik(ref, cfg), rtol=0, atol=1e-4)
            assert np.array_equal(T._score(fast, cfg), T._score(ref, cfg))
            hidden += int((ref.facing & ~ref.expected & (ref.z_obs > 0)).sum())
            kept += int(ref.measured.sum())
    assert hidden > 100 and kept > 100  # the other tracks' surfaces claimed some points, not all


def test_fast_self_visibility_matches_the_reference(cases):
    for view, pts, s, _, cfg in cases:
        for k in range(0, len(s.R), 30):
            pose = np.eye(4)
            pose[:3, :3], pose[:3, 3] = s.R[k], s.t[k]
            assert np.array_equal(T._self_visible_fast(view, pts, pose, cfg), T._self_visible(view, pts, pose, cfg))


def _reference_point_to_plane(view, pr, pose, cfg):
    """The point-to-plane terms as the trackers computed them before the fast path."""
    m = pr.measured[0]
    p, n = pr.p_cam[0][m], pr.n_cam[0][m]
    q = np.stack([pr.u[0][m], pr.v[0][m], np.ones(len(p))], 1) @ np.linalg.inv(view.K).T * pr.z_obs[0][m][:, None]
    r = np.einsum("pi,pi->p", n, q - p)
    z_pred = pr.z_pred[0][m]
    sig = cfg.sigma(z_pred, pr.f)
    g = (1 - cfg.p_occluded - cfg.p_outlier) * np.exp(-0.5 * (r / sig) ** 2) / (np.sqrt(2 * np.pi) * sig)
    wt = g / (g + cfg.p_outlier / cfg.depth_range + cfg.p_occluded / np.maximum(z_pred, 0.1))
    c = pose[:3, 3] @ view.R_cw.T + view.t_cw
    J = (-np.stack([n, np.cross(p - c, n)], 1) @ view.R_cw).reshape(-1, 6)
    return J, r, wt / sig**2


def test_point_to_plane_terms_match_the_reference(cases):
    for view, pts, s, others, cfg in cases:
        sub = T._seen_subset(view, pts, s.prior, cfg)
        pr = T._project_fast(view, sub, s.prior[None, :3, :3], s.prior[None, :3, 3], cfg, others)
        if pr.measured.sum() < 6:
            continue
        for a, b in zip(T._point_to_plane(view, pr, s.prior, cfg), _reference_point_to_plane(view, pr, s.prior, cfg)):
            assert np.allclose(a, b, rtol=1e-9, atol=1e-12)


def test_one_vector_rotation_matches_exp_so3():
    rng = np.random.default_rng(0)
    for w in [np.zeros(3), np.array([1e-14, 0, 0]), *rng.normal(0, 0.3, (20, 3)), np.array([np.pi - 1e-9, 0, 0])]:
        assert np.allclose(T._rotation(*w), T.exp_so3(w)[0], rtol=0, atol=1e-14)


def _stacked_refinement_inputs(cases):
    subsets = [T._seen_subset(view, pts, s.prior, cfg) for view, pts, s, _, cfg in cases[: len(cases) // 2]]
    return T._stack(subsets), subsets


def test_stacked_refinement_and_score_match_each_track_alone(cases):
    """All tracks refined and scored at once give each track's own :func:`_refine_pose` and score."""
    real = cases[: len(cases) // 2]
    view, cfg, occluders = real[0][0], real[0][4], real[0][3].occluders
    st, subsets = _stacked_refinement_inputs(cases)
    means = np.stack([s.prior for _, _, s, _, _ in real])
    means[:, :3, 3] += 0.004  # a few mm off, so the refinement has something to do
    refined = T._refine_poses(view, st, means, cfg, occluders, 2)
    scores = T._score_stacked(T._project_stacked(view, st, refined, cfg, occluders), st, cfg)
    for k, (_, _, _, others, _) in enumerate(real):
        alone = T._refine_pose(view, subsets[k], means[k], cfg, others, 2)
        assert np.allclose(refined[k], alone, rtol=0, atol=1e-12)
        pr = T._project_fast(view, subsets[k], alone[None, :3, :3], alone[None, :3, 3], cfg, others)
        assert scores[k] == pytest.approx(T._score(pr, cfg)[0], abs=1e-12)
    assert np.abs(refined[:, :3, 3] - means[:, :3, 3]).max() > 1e-3


def test_the_particle_tracker_update_matches_its_per_track_reference(frames):
    """``update`` (stacked refinement) against the same tracker correcting one track at a time."""
    first = frames[0]
    ests = [PoseEstimate(o.label, o.category_id, o.T_cam_obj, 1.0, o.instance_id) for o in first.objects]
    stacked, alone = T.ParticleTracker(seed=3), T.ParticleTracker(seed=3)
    alone._correct_all = lambda states, view, pts: T._Tracker._correct_all(alone, states, view, pts)
    for tr in (stacked, alone):
        tr.initialize(ests, first.camera, first.depth)
    for f in frames[1:]:
        a, b = stacked.update(f.depth, f.camera, 0.1), alone.update(f.depth, f.camera, 0.1)
        for ta, tb in zip(a, b):
            assert np.allclose(ta.T_world_obj, tb.T_world_obj, rtol=0, atol=1e-9)
            assert ta.score == pytest.approx(tb.score, abs=1e-9) and ta.status == tb.status
