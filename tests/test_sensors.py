"""Depth noise models (tablesim.sensors) on small synthetic images."""

import math

import numpy as np
import pytest

from tablesim import sensors as S
from tablesim.errors import ConfigError

H, W = 120, 160
F = 429.6  # the thesis camera's focal length: a 160x120 window of its 640x480 image
K = np.array([[F, 0.0, (W - 1) / 2], [0.0, F, (H - 1) / 2], [0.0, 0.0, 1.0]])
ONLY_AXIAL = dict(quantize=False, lateral_sigma_px=0.0, shadow=False, edge_drop=0.0, grazing_start_deg=90.0)


def rays():
    u = (np.arange(W) - K[0, 2]) / K[0, 0]
    v = (np.arange(H) - K[1, 2]) / K[1, 1]
    return np.meshgrid(u, v)  # x/z, y/z of every pixel


def plane(z0: float, tilt_deg: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Depth of a plane through (0, 0, z0) whose normal is tilted by ``tilt_deg`` about the camera x axis, and the
    true angle between its normal and each pixel's viewing ray (radians). Beyond its horizon: 0."""
    a = math.radians(tilt_deg)
    xr, yr = rays()
    n = np.array([0.0, -math.sin(a), -math.cos(a)])
    ndotr = n[1] * yr + n[2]
    with np.errstate(divide="ignore"):
        z = np.where(ndotr < -1e-9, -math.cos(a) * z0 / ndotr, 0.0)
    z = np.where(z < 50, z, 0.0).astype(np.float32)
    cos = np.abs(ndotr) / np.sqrt(xr**2 + yr**2 + 1)
    return z, np.arccos(np.clip(cos, 0, 1))


def scene_depth() -> np.ndarray:
    """A table-like plane at 1.2 m, a box at 0.9 m, a sphere, and a hole (no measurement)."""
    d = np.full((H, W), 1.2, np.float32)
    d[30:70, 20:60] = 0.9
    xr, yr = rays()
    c, r = np.array([0.08, 0.03, 1.0]), 0.06  # sphere centre (m), radius
    b = xr * c[0] + yr * c[1] + c[2]
    rr = xr**2 + yr**2 + 1
    disc = b**2 - rr * (c @ c - r**2)
    hit = disc > 0
    t = (b - np.sqrt(np.where(hit, disc, 0))) / rr
    d = np.where(hit, np.minimum(d, t), d).astype(np.float32)
    d[90:110, 120:150] = 0.0
    return d


# ---------------------------------------------------------------------------------------------- depth noise


def test_none_returns_equal_copy():
    d = scene_depth()
    out = S.apply_depth_noise(d, K, "none", np.random.default_rng(0))
    assert out is not d and out.dtype == np.float32 and np.array_equal(out, d)


@pytest.mark.parametrize("model", ["kinect", "thesis", "heavy"])
def test_depth_models_seeded_and_well_formed(model):
    d = scene_depth()
    before = d.copy()
    a = S.apply_depth_noise(d, K, model, np.random.default_rng(5))
    b = S.apply_depth_noise(d, K, model, np.random.default_rng(5))
    c = S.apply_depth_noise(d, K, model, np.random.default_rng(6))
    assert np.array_equal(d, before)  # input untouched
    assert a.tobytes() == b.tobytes() and a.tobytes() != c.tobytes()
    assert a.dtype == np.float32 and a.shape == d.shape and np.isfinite(a).all() and (a >= 0).all()
    assert (a[d == 0] == 0).all()  # no depth invented in holes
    assert 0 < np.abs(a - d)[(a > 0)].max() < 0.35  # edge jitter may swap fg (0.9 m) and bg (1.2 m)


@pytest.mark.parametrize("z0", [0.8, 2.0])
def test_kinect_axial_std_is_nguyen_sigma(z0):
    d, _ = plane(z0)
    out = S.kinect_noise(d, K, np.random.default_rng(0), **ONLY_AXIAL)
    v = out > 0
    assert v.mean() == 1.0
    expected = S.depth_noise_sigma("kinect", z0)
    assert expected == pytest.approx(0.0012 + 0.0019 * (z0 - 0.4) ** 2, rel=1e-9)
    assert np.std(out[v] - d[v]) == pytest.approx(expected, rel=0.05)


def test_kinect_std_with_quantization_matches_sigma_and_grows():
    """With quantization on the total std stays Nguyen's sigma_z (the Gaussian part is reduced to make room)."""
    stds = []
    for z0 in (0.8, 2.0):
        d, _ = plane(z0, tilt_deg=30.0)  # a slanted plane spans many disparity steps
        out = S.kinect_noise(d, K, np.random.default_rng(1), lateral_sigma_px=0.0, shadow=False, edge_drop=0.0)
        v = (out > 0) & (d > 0)
        assert v.mean() > 0.99
        expected = np.sqrt(np.mean(S.depth_noise_sigma("kinect", d[v], fx=F) ** 2))
        std = np.std(out[v] - d[v])
        assert std == pytest.approx(expected, rel=0.2)
        stds.append(std)
    assert stds[1] > 2.5 * stds[0]


def test_kinect_quantization_lies_on_disparity_grid():
    d, _ = plane(1.5, tilt_deg=40.0)
    out = S.kinect_noise(d, K, np.random.default_rng(0), axial=False, **{**ONLY_AXIAL, "quantize": True})
    v = out > 0
    disp8 = F * 0.075 / out[v].astype(np.float64) * 8
    assert np.abs(disp8 - np.rint(disp8)).max() < 1e-3
    step = S.KinectNoise().quantization_step(1.5, F)
    assert step == pytest.approx(1.5**2 / (8 * F * 0.075))
    assert np.abs(out[v] - d[v]).max() <= 0.5 * S.KinectNoise().quantization_step(d[v].max(), F) * 1.01
    assert np.array_equal(S.disparity_quantize(out, F), out)  # idempotent


def test_viewing_angles_match_the_true_angles():
    d, theta = plane(1.0, tilt_deg=60.0)
    est = S.viewing_angles(d, K)
    inner = (d > 0) & (d < 3)
    inner[:2], inner[-2:], inner[:, :2], inner[:, -2:] = False, False, False, False
    assert np.degrees(np.abs(est - theta)[inner]).max() < 0.5


def test_kinect_grazing_plane_loses_most_pixels_and_fronto_plane_none():
    d, theta = plane(1.0, tilt_deg=85.0)
    out = S.kinect_noise(d, K, np.random.default_rng(0))
    deg = np.degrees(theta)
    near85 = (d > 0) & (np.abs(deg - 85) < 1)
    steep = (d > 0) & (deg > 87.5)
    assert near85.sum() > 300 and steep.sum() > 300
    assert (out[near85] > 0).mean() < 0.3  # expected drop probability about 0.83
    assert (out[steep] > 0).mean() < 0.02
    d, theta = plane(1.0, tilt_deg=68.0)
    out = S.kinect_noise(d, K, np.random.default_rng(0))
    mild = (d > 0) & (np.degrees(theta) < 74.5)  # below the grazing limit: no loss
    assert mild.sum() > 10000 and (out[mild] > 0).mean() > 0.995
    flat, _ = plane(1.0)
    kept = S.kinect_noise(flat, K, np.random.default_rng(0)) > 0
    assert kept.mean() > 0.999


@pytest.mark.parametrize("p", [0.5, 0.2])
def test_kinect_step_edge_drop_probability(p):
    d = np.full((H, W), 1.5, np.float32)
    d[:, : W // 2] = 0.8  # a vertical step edge: foreground left, background right
    edges = S.depth_discontinuities(d, 0.04)
    assert edges.sum() == 2 * H  # one column each side
    out = S.kinect_noise(d, K, np.random.default_rng(3), edge_drop=p, shadow=False, lateral_sigma_px=0.0)
    dropped = out == 0
    assert dropped[edges].mean() == pytest.approx(p, abs=0.07)
    assert dropped[~edges].mean() < 0.002


def test_kinect_projector_shadow_band_left_of_objects():
    d = np.full((H, W), 1.2, np.float32)
    d[40:80, 80:120] = 0.8
    width = F * 0.075 * (1 / 0.8 - 1 / 1.2)  # 13.4 px for this step
    only_shadow = dict(axial=False, quantize=False, lateral_sigma_px=0.0, edge_drop=0.0, grazing_start_deg=90.0)
    out = S.kinect_noise(d, K, np.random.default_rng(0), **only_shadow)
    holes = out == 0
    assert holes[40:80, 80 - round(width) : 80].all() and not holes[40:80, : 80 - round(width) - 1].any()
    assert not holes[:, 80:].any() and not holes[:40].any() and not holes[80:].any()
    mirrored = S.kinect_noise(d, K, np.random.default_rng(0), projector_side=-1, **only_shadow) == 0
    assert mirrored[40:80, 120 : 120 + round(width)].all() and not mirrored[:, :120].any()


@pytest.mark.parametrize("model, bound", [("thesis", 0.007), ("heavy", 0.060)])
def test_thesis_noise_bounded_and_spatially_varying(model, bound):
    d, _ = plane(1.0)
    out = S.apply_depth_noise(d, K, model, np.random.default_rng(2))
    err = (out - d).astype(np.float64)
    assert (out > 0).all()
    assert np.abs(err).max() <= bound + 1e-5  # "noise between 0 mm and 7 mm" (60 mm heavy)
    assert np.abs(np.diff(err, axis=1)).max() <= 2 * bound + 1e-5  # neighbours differ by at most 14 mm
    assert 0 < err.std() < bound
    blocks = err.reshape(H // 10, 10, W // 10, 10).std(axis=(1, 3))
    assert blocks.max() <= bound / math.sqrt(3) * 1.25  # local std below the documented max local sigma
    assert blocks.max() > 0.4 * bound / math.sqrt(3) and blocks.min() < 0.25 * bound / math.sqrt(3)  # varies
    assert S.depth_noise_sigma(model, 1.0) == pytest.approx(bound / math.sqrt(3))
    assert S.depth_noise_sigma(model, 1.0, distribution="gaussian") == pytest.approx(bound)


def test_thesis_gaussian_local_sigma_bounded():
    d, _ = plane(1.0)
    out = S.thesis_noise(d, K, np.random.default_rng(4), distribution="gaussian", max_blur=0.0)
    blocks = (out - d).astype(np.float64).reshape(H // 10, 10, W // 10, 10).std(axis=(1, 3))
    assert blocks.max() <= 0.007 * 1.25 and blocks.max() > 0.007 * 0.5


@pytest.mark.parametrize("model", ["thesis", "heavy", "kinect"])
def test_noise_never_blurs_into_holes_or_across_edges(model):
    fg, bg = 0.8, 1.5
    d = np.full((H, W), bg, np.float32)
    d[20:100, 30:90] = fg
    d[50:70, 100:140] = 0.0  # a hole in the background
    d[60:64, 50:54] = 0.0  # a small hole in the foreground
    bound = {"thesis": 0.007, "heavy": 0.060, "kinect": 0.03}[model]
    for seed in range(3):
        out = S.apply_depth_noise(d, K, model, np.random.default_rng(seed))
        assert (out[d == 0] == 0).all()
        v = out > 0
        near_fg = np.abs(out - fg) <= bound + 1e-5
        near_bg = np.abs(out - bg) <= bound + 1e-5
        assert (near_fg | near_bg)[v].all()  # no depth between the object and the background


def test_blur_smooths_noise_on_planes():
    d, _ = plane(1.0)
    sharp = S.thesis_noise(d, K, np.random.default_rng(0), max_blur=0.0)
    blurred = S.thesis_noise(d, K, np.random.default_rng(0), max_blur=1.0)
    rough = lambda a: np.abs(np.diff(a.astype(np.float64), axis=1)).mean()  # noqa: E731
    assert rough(blurred) < 0.8 * rough(sharp)


def test_depth_noise_errors():
    d = scene_depth()
    with pytest.raises(ConfigError, match="depth noise model.*heavy, kinect, kinect_holes, none, thesis"):
        S.apply_depth_noise(d, K, "realsense", np.random.default_rng(0))
    with pytest.raises(ConfigError, match="unknown KinectNoise parameter"):
        S.kinect_noise(d, K, np.random.default_rng(0), sigma=0.01)
    with pytest.raises(ConfigError, match="probability"):
        S.kinect_noise(d, K, np.random.default_rng(0), edge_drop=1.5)
    with pytest.raises(ConfigError, match="distribution"):
        S.thesis_noise(d, K, np.random.default_rng(0), distribution="laplace")
    bad = d.copy()
    bad[0, 0] = np.nan
    for arg, msg in [(bad, "finite"), (d[None], r"\(H, W\)"), ((d * 1000).astype(np.uint16), "floating")]:
        with pytest.raises(ConfigError, match=msg):
            S.apply_depth_noise(arg, K, "kinect", np.random.default_rng(0))
    with pytest.raises(ConfigError, match="3x3"):
        S.apply_depth_noise(d, np.eye(2), "thesis", np.random.default_rng(0))
    with pytest.raises(ConfigError, match="Generator"):
        S.apply_depth_noise(d, K, "thesis", 3)


# ---------------------------------------------------------------------------------------------- depth sensor
def test_depth_sensor_reads_noise_then_range_cut_into_a_new_frame():
    from dataclasses import replace

    from tablesim.frame import Frame
    from tablesim.geometry import Camera, CameraIntrinsics

    d = scene_depth()
    cam = Camera(CameraIntrinsics(W, H, F, F, K[0, 2], K[1, 2]), np.eye(4), 0.5, 1.0)
    frame = Frame(np.zeros((H, W, 3), np.uint8), d, np.zeros((H, W), np.int32), cam, ())
    sensor = S.DepthSensor("thesis", near=0.5, far=1.0, max_blur=0.0)
    read = sensor.read(frame, np.random.default_rng(3))
    want = S.apply_depth_noise(d, K, "thesis", np.random.default_rng(3), max_blur=0.0)
    want[(want < 0.5) | (want > 1.0)] = 0.0
    assert isinstance(read, Frame) and read.depth.dtype == np.float32 and np.array_equal(read.depth, want)
    assert read.depth.min() == 0.0 and read.depth.max() <= 1.0 and np.array_equal(frame.depth, d)  # clean kept
    assert read.rgb is frame.rgb and replace(read, depth=d).depth is d
    ideal = S.DepthSensor(near=0.5, far=1.0).read(frame, np.random.default_rng(0)).depth
    assert np.array_equal(ideal, np.where((d >= 0.5) & (d <= 1.0), d, 0.0))
    with pytest.raises(ConfigError, match="near < far"):
        S.DepthSensor("kinect", near=2.0, far=1.0)
    with pytest.raises(ConfigError, match="depth noise model"):
        S.DepthSensor("realsense", near=0.5, far=1.0)


def test_check_depth_is_the_one_validator():
    from tablesim.depth import check_depth

    d = scene_depth()
    assert check_depth(d) is d
    nan = d.copy()
    nan[0, 0] = np.nan
    assert check_depth(nan, (H, W), nonfinite="zero")[0, 0] == 0.0
    for arg, kw, msg in [(nan, {}, "1 NaN or infinite"), (-d, {}, "depth >= 0"), (d[None], {}, r"\(H, W\)"),
                         (d.astype(np.uint16), {}, "floating"), (d, {"shape": (H, W + 1)}, "camera's shape")]:
        with pytest.raises(ConfigError, match=msg):
            check_depth(arg, **kw)



def test_check_depth_far_plane_and_infinities():
    """The min / max fast path refuses what the full checks refuse and passes the rest unchanged."""
    from tablesim.depth import check_depth
    from tablesim.errors import DepthUnitsError

    d = scene_depth()
    far = float(d.max()) + 0.5
    assert check_depth(d, far=far) is d
    some_beyond = d.copy()
    some_beyond[: H // 4] = far + 1.0  # a quarter of the pixels beyond the far plane: still metres
    assert check_depth(some_beyond, far=far) is some_beyond
    with pytest.raises(DepthUnitsError, match="looks like millimetres"):
        check_depth(d * 1000, far=far)
    for bad in (np.inf, -np.inf):
        img = d.copy()
        img[1, 2] = bad
        assert check_depth(img, nonfinite="zero")[1, 2] == 0.0
        with pytest.raises(ConfigError, match="1 NaN or infinite"):
            check_depth(img)

def test_named_streams_keep_the_former_salts():
    from tablesim import seeding

    def draw(g):
        return g.integers(0, 2**32, 4).tolist()

    assert draw(seeding.stream(4, 2, purpose="depth_noise")) == draw(
        np.random.default_rng(np.random.SeedSequence([4, 2, 1])))
    assert draw(seeding.stream(4, 2, 5, purpose="track_depth_noise")) == draw(
        np.random.default_rng(np.random.SeedSequence([4, 2, 5, 7])))
    assert draw(seeding.sample_rng(4, 2)) == draw(np.random.default_rng(np.random.SeedSequence([4, 2])))
    with pytest.raises(ConfigError, match="unknown random stream purpose 'noise'; expected one of: camera_view, "
                                          "crop_jitter"):
        seeding.stream(4, 2, purpose="noise")


def test_importing_sensors_does_not_import_albumentations():
    import subprocess
    import sys

    code = "import sys, tablesim.sensors; print('albumentations' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


def test_dark_surfaces_lose_depth_with_kinect_holes():
    from tablesim.sensors import DepthSensor, apply_depth_noise

    H, W = 60, 80
    depth = np.full((H, W), 1.0, np.float32)
    rgb = np.full((H, W, 3), 200, np.uint8)
    rgb[:, : W // 2] = 10  # a dark left half
    K = np.array([[80.0, 0, 39.5], [0, 80.0, 29.5], [0, 0, 1]])
    out = DepthSensor("kinect_holes", near=0.4, far=7.0).measure(depth, K, np.random.default_rng(0), rgb)
    dark_lost = (out[:, : W // 2] == 0).mean()
    bright_lost = (out[:, W // 2 + 2 :] == 0).mean()
    assert dark_lost > 0.6 and bright_lost < 0.05
    # the plain Kinect model does not read the rgb: the same stream gives the same bytes with or without it
    a = apply_depth_noise(depth, K, "kinect", np.random.default_rng(1))
    b = DepthSensor("kinect", near=0.0, far=100.0).measure(depth, K, np.random.default_rng(1), rgb)
    assert np.array_equal(a, b)
    with pytest.raises(ConfigError, match="needs the frame's rgb"):
        apply_depth_noise(depth, K, "kinect_holes", np.random.default_rng(0))
