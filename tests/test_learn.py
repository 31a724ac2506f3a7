"""The learned segmenter's groundwork: targets, network, training loop, checkpoints, segmenter interface."""

import csv
from dataclasses import replace

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from tablesim.errors import AssetError, ConfigError  # noqa: E402
from tablesim.learn import train as train_module  # noqa: E402
from tablesim.learn.checkpoint import load_checkpoint  # noqa: E402
from tablesim.learn.data import SegmentationDataset, build_targets, instance_map  # noqa: E402
from tablesim.learn.model import (  # noqa: E402
    GROUPING_VERSION,
    IN_CHANNELS,
    ModelConfig,
    PanopticNet,
    feature_focal,
    group_instances,
    prepare_input,
    surface_slopes,
    votes_agree,
)
from tablesim.learn.train import TrainConfig, train  # noqa: E402

from conftest import SMALL_CAMERA as CAMERA  # noqa: E402
from conftest import small_dataset  # noqa: E402

RES = (160, 120)
TINY = {"channels": [8, 16, 24, 32], "decoder": [24, 16, 8], "head": 8}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return small_dataset(tmp_path_factory, "learn", num=12, preset="clutter", seed=21, shard_size=6,
                         split="train=0.75,val=0.25", camera=dict(CAMERA))


def _cfg(dataset, out, **kw):
    base = dict(data=str(dataset), out=str(out), epochs=1, augment="none", width=RES[0], height=RES[1],
                batch_size=4, lr=5e-3, warmup_steps=1, workers=0, threads=2, model=dict(TINY), classifier_epochs=0)
    return TrainConfig(**{**base, **kw})


def _iou(a, b):
    return (a & b).sum() / max(1, (a | b).sum())


def test_targets_group_back_to_the_instances(dataset):
    ds = SegmentationDataset(dataset, "train", RES, "none")
    # the raw grouping: an occluder may cut a visible mask in two, which the largest-component step would trim
    cfg = ModelConfig(num_classes=len(ds.classes), width=RES[0], height=RES[1], min_pixels=1, largest_component=False)
    checked = 0
    for k in range(len(ds)):
        _, _, inst, classes = ds.load(k)
        t = build_targets(inst, classes, cfg.centre_sigma)
        assert t.centre.max() == pytest.approx(1.0) and t.semantic.max() <= len(ds.classes)
        one_hot = torch.nn.functional.one_hot(torch.from_numpy(t.semantic), len(ds.classes) + 1).permute(2, 0, 1)
        found = group_instances(one_hot.float(), torch.from_numpy(t.centre), torch.from_numpy(t.offset), cfg)
        assert len(found) == len(t.instance_ids)
        for iid in t.instance_ids:
            gt = inst == iid
            best = max(found, key=lambda f: _iou(f.mask, gt))
            assert _iou(best.mask, gt) == pytest.approx(1.0)
            assert best.class_index == classes[iid - 1]
            checked += 1
    assert checked >= 20


def test_targets_of_a_hand_made_map():
    inst = np.zeros((20, 30), np.uint16)
    inst[2:7, 3:8] = 1  # centre (4, 5)
    inst[10:19, 20:29] = 2  # centre (14, 24)
    t = build_targets(inst, [3, 7], sigma=1.5)
    assert t.centres.tolist() == [[4, 5], [14, 24]]
    assert t.semantic[4, 5] == 3 and t.semantic[14, 24] == 7 and t.semantic[0, 0] == 0
    assert t.offset[:, 2, 3].tolist() == [2, 2] and t.offset[:, 18, 28].tolist() == [-4, -4]
    assert t.centre[4, 5] == 1.0 and t.centre[0, 29] < 1e-3
    assert instance_map([inst == 1, inst == 2], inst.shape).tolist() == inst.tolist()


def test_augmented_items_are_seeded_and_consistent(dataset):
    a = SegmentationDataset(dataset, "train", RES, "medium", seed=3)
    b = SegmentationDataset(dataset, "train", RES, "medium", seed=3)
    x, y = a[2], b[2]
    assert all(torch.equal(x[k], y[k]) for k in x)
    a.set_epoch(1)
    assert not torch.equal(a[2]["input"], x["input"])
    for k in range(len(a)):
        rgb, depth, t = a.item(k)
        assert rgb.shape == (RES[1], RES[0], 3) and depth.shape == (RES[1], RES[0])
        assert ((t.semantic > 0) == (t.offset_weight > 0)).all()


def test_forward_shapes():
    cfg = ModelConfig(num_classes=10, width=RES[0], height=RES[1])
    out = PanopticNet(cfg).eval()(torch.zeros(2, IN_CHANNELS, RES[1], RES[0]))
    assert out["semantic"].shape == (2, 11, RES[1], RES[0])
    assert out["centre"].shape == (2, 1, RES[1], RES[0]) and out["offset"].shape == (2, 2, RES[1], RES[0])


def test_overfit_checkpoint_resume_and_segmenter(dataset, tmp_path):
    out = tmp_path / "model.pt"
    cfg = _cfg(dataset, out, epochs=6, limit=8, batch_size=8, val_limit=3, classifier_epochs=2)
    res = train(cfg, log=lambda *_: None)
    losses = [r["train_loss"] for r in res["history"]]
    assert losses[-1] < 0.7 * losses[0], losses
    csv_path = tmp_path / "model_losses.csv"
    rows = list(csv.DictReader(open(csv_path)))
    assert [int(r["epoch"]) for r in rows] == list(range(1, 7)) and float(rows[0]["val_loss"]) > 0
    assert (tmp_path / "model_losses.png").stat().st_size > 1000
    data = load_checkpoint(out)
    assert data["epoch"] == 6 and "optimizer" in data and len(data["class_names"]) == 10
    assert len(data["classifier_history"]) == 2 and "classifier" in data
    clf_rows = list(csv.DictReader(open(tmp_path / "model_classifier.csv")))
    assert [int(r["epoch"]) for r in clf_rows] == [1, 2] and 0 <= float(clf_rows[-1]["val_acc"]) <= 1
    cal = data["model_config"]["extra"]["calibration"]  # chosen on the val split, stored in the config
    assert data["model_config"]["nms_kernel"] == cal["nms_kernel"] and 0 <= cal["detection_rate"] <= 1
    assert data["model_config"]["vote_radius"] == cal["vote_radius"]

    with pytest.raises(ConfigError, match="--resume"):
        train(cfg, log=lambda *_: None)
    more = train(_cfg(dataset, out, epochs=7, limit=8, batch_size=8, val_limit=3), resume=True, log=lambda *_: None)
    assert [r["epoch"] for r in more["history"]] == list(range(1, 8)) and len(more["step_losses"]) == 1
    assert load_checkpoint(out)["epoch"] == 7 and len(more["classifier_history"]) == 0  # classifier_epochs=0

    from tablesim.learn.checkpoint import export_checkpoint

    exported = export_checkpoint(out, tmp_path / "export.pt")
    shipped = load_checkpoint(exported)
    assert "optimizer" not in shipped and "classifier" not in shipped
    with_clf = export_checkpoint(tmp_path / "model.pt", tmp_path / "model_copy.pt")  # resumed without: none
    assert "classifier" not in load_checkpoint(with_clf)
    for n, refit in ((1, True), (1, False), (2, True)):  # a finished network: its classifier is fit (again) only
        lines = []  # when the stored one was fit for another number of epochs
        res = train(_cfg(dataset, out, epochs=7, limit=8, batch_size=8, val_limit=3, classifier_epochs=n),
                    resume=True, log=lines.append)
        assert len(res["step_losses"]) == 0 and len(res["classifier_history"]) == n
        assert any(t.startswith("classifier epoch") for t in lines) == refit
        assert len(load_checkpoint(out)["classifier_history"]) == n
    assert "network_instances" in res["classifier_history"][-1]  # fit on the network's own masks as well
    lines = []  # --refit-classifier: fit again although it was fit for as many epochs
    train(_cfg(dataset, out, epochs=7, limit=8, batch_size=8, val_limit=3, classifier_epochs=2), resume=True,
          log=lines.append, refit_classifier=True)
    assert any(t.startswith("classifier epoch") for t in lines) and not any(t.startswith("epoch ") for t in lines)
    with pytest.raises(ConfigError, match="--refit-classifier with --resume"):
        train(_cfg(dataset, tmp_path / "new.pt", epochs=1, classifier_epochs=1), refit_classifier=True)
    stale = load_checkpoint(out)  # calibrated for an older grouping: calibrated and fit again on its masks
    stale["model_config"]["extra"]["calibration"]["grouping"] -= 1
    torch.save(stale, out)
    lines = []
    train(_cfg(dataset, out, epochs=7, limit=8, batch_size=8, val_limit=3, classifier_epochs=2), resume=True,
          log=lines.append)
    assert any(t.startswith("grouping calibrated") for t in lines) and any(t.startswith("classifier epoch")
                                                                            for t in lines)
    assert load_checkpoint(out)["model_config"]["extra"]["calibration"]["grouping"] == GROUPING_VERSION

    from tablesim.dataset.reader import DatasetReader
    from tablesim.perception.learned import LearnedSegmenter

    seg = LearnedSegmenter(out)
    assert seg.needs_truth is False
    s = DatasetReader(dataset).split("train")[0]
    big_rgb = np.repeat(np.repeat(s.rgb, 2, 0), 2, 1)  # a 2x frame: masks must come back at its resolution
    big_depth = np.repeat(np.repeat(s.depth, 2, 0), 2, 1)
    big_camera = replace(s.camera, intrinsics=s.camera.intrinsics.scaled(2))
    for rgb, depth, camera in ((s.rgb, s.depth, s.camera), (big_rgb, big_depth, big_camera)):
        dets = seg(rgb, depth, camera)
        for d in dets:
            assert d.mask.shape == depth.shape and d.mask.dtype == bool and d.mask.any()
            assert 0 <= d.score <= 1 and d.label in data["class_names"] and 1 <= d.category_id <= 10


def test_training_is_deterministic(dataset, tmp_path):
    a = train(_cfg(dataset, tmp_path / "a.pt", max_steps=2, val_split=None), log=lambda *_: None)
    b = train(_cfg(dataset, tmp_path / "b.pt", max_steps=2, val_split=None), log=lambda *_: None)
    assert len(a["step_losses"]) == 2 and a["step_losses"] == b["step_losses"]


def test_init_starts_from_a_checkpoints_weights(dataset, tmp_path):
    a = tmp_path / "a.pt"
    train(_cfg(dataset, a, max_steps=2, val_split=None), log=lambda *_: None)
    stats = ("running_mean", "running_var", "num_batches_tracked")  # batch-norm statistics move without lr
    base = {k: v for k, v in load_checkpoint(a)["model"].items() if not k.endswith(stats)}
    lines = []  # lr 0: the one step changes no weight, so the run's weights are those it started from
    train(_cfg(dataset, tmp_path / "b.pt", max_steps=1, val_split=None, lr=0.0, init=str(a), seed=5), log=lines.append)
    got = load_checkpoint(tmp_path / "b.pt")
    assert all(torch.equal(got["model"][k], v) for k, v in base.items())
    assert got["model_config"]["extra"]["init"] == str(a) and any(t.startswith("initialised") for t in lines)
    train(_cfg(dataset, tmp_path / "c.pt", max_steps=1, val_split=None, lr=0.0, seed=5), log=lambda *_: None)
    assert not all(torch.equal(load_checkpoint(tmp_path / "c.pt")["model"][k], v) for k, v in base.items())

    from tablesim.learn.checkpoint import save_checkpoint  # other classes: the class-sized layers start afresh

    two = PanopticNet(ModelConfig(num_classes=2, width=RES[0], height=RES[1], **TINY))
    save_checkpoint(tmp_path / "two.pt", two, ["cube", "sphere"], [1, 2], epoch=1)
    lines = []
    train(_cfg(dataset, tmp_path / "d.pt", max_steps=1, val_split=None, lr=0.0, init=str(tmp_path / "two.pt")),
          log=lines.append)
    got, old = load_checkpoint(tmp_path / "d.pt")["model"], two.state_dict()
    fresh = [k for k in got if got[k].shape != old[k].shape]
    assert fresh and all(torch.equal(got[k], old[k]) for k in got if k not in fresh and not k.endswith(stats))
    assert any("start afresh" in t for t in lines) and len(load_checkpoint(tmp_path / "d.pt")["class_names"]) == 10
    with pytest.raises(ConfigError, match="--resolution"):
        train(_cfg(dataset, tmp_path / "e.pt", width=320, height=240, init=str(a)), log=lambda *_: None)


def test_bad_checkpoints_give_clear_errors(tmp_path):
    with pytest.raises(AssetError, match="found no file"):
        load_checkpoint(tmp_path / "missing.pt")
    bad = tmp_path / "corrupt.pt"
    bad.write_bytes(b"this is not a checkpoint")
    with pytest.raises(AssetError, match="corrupt"):
        load_checkpoint(bad)
    torch.save({"weights": 1}, tmp_path / "other.pt")
    with pytest.raises(AssetError, match="tablesim segmenter checkpoint"):
        load_checkpoint(tmp_path / "other.pt")

    from tablesim.learn.checkpoint import save_checkpoint

    model = PanopticNet(ModelConfig(num_classes=2, width=RES[0], height=RES[1], **TINY))
    save_checkpoint(tmp_path / "two.pt", model, ["cube", "sphere"], [1, 2], epoch=1)
    with pytest.raises(ConfigError, match="catalog"):
        load_checkpoint(tmp_path / "two.pt")


def test_missing_shipped_checkpoint_says_how_to_train(monkeypatch, tmp_path):
    import tablesim.perception.learned as learned

    monkeypatch.setattr(learned, "default_checkpoint", lambda: tmp_path / "segmenter.pt")
    with pytest.raises(ConfigError, match="tablesim train"):
        learned.LearnedSegmenter()


def test_the_learned_segmenter_reads_the_frame_with_its_camera():
    """The shipped segmenter measures a frame with the camera it is given: the default camera (at any image size)
    gives the same heads as no camera; another K gives other slopes; a camera of another size is refused."""
    from tablesim.camera import DEFAULT_CAMERA
    from tablesim.geometry import Camera, CameraIntrinsics
    from tablesim.perception.learned import LearnedSegmenter

    seg = LearnedSegmenter()
    depth, _ = _box_frame(107.4, 107.4, 79.5, 59.5)
    rgb = np.full(depth.shape + (3,), 128, np.uint8)
    plain = seg.predict(rgb, depth)[0]
    same = seg.predict(rgb, depth, DEFAULT_CAMERA.scaled(160, 120).intrinsics())[0]
    other = seg.predict(rgb, depth, CameraIntrinsics(160, 120, 150.0, 120.0, 84.0, 55.0))[0]
    assert torch.equal(plain, same) and not torch.equal(plain, other)
    wrong = Camera(CameraIntrinsics(320, 240, 200.0, 200.0, 159.5, 119.5), np.eye(4))
    with pytest.raises(ConfigError, match="camera of the image's size 160x120, found 320x240"):
        seg(rgb, depth, wrong)


def test_joining_split_instances_is_an_option_off_by_default(monkeypatch):
    import tablesim.learn.classify as C
    from tablesim.perception.learned import LearnedSegmenter

    calls = []
    real = C.merge_splits
    monkeypatch.setattr(C, "merge_splits", lambda *a, **k: calls.append(1) or real(*a, **k))
    depth, _ = _box_frame(107.4, 107.4, 79.5, 59.5)
    rgb = np.full(depth.shape + (3,), 128, np.uint8)
    plain = LearnedSegmenter()
    found = plain(rgb, depth)
    assert calls == [] and plain.join_splits is False
    assert found  # the slab is an instance: so the joining step has something to run on when asked
    LearnedSegmenter(join_splits=True)(rgb, depth)
    assert calls == [1]


def test_several_datasets_train_together(dataset):
    one = SegmentationDataset(dataset, "train", RES, "none")
    two = SegmentationDataset([dataset, dataset], "train", RES, "none")
    assert len(two) == 2 * len(one)
    for k in (0, len(one) - 1):
        assert all(torch.equal(one[k][key], two[len(one) + k][key]) for key in one[k])
    assert len(SegmentationDataset([dataset], "val", RES, "none")) == len(one) // 3
    from tablesim.errors import DatasetError

    with pytest.raises(DatasetError, match="split 'test'"):
        SegmentationDataset([dataset], "test", RES, "none")


def test_surface_slopes_of_a_tilted_plane():
    """A plane Z = z0 + s X seen by the presets' camera has dz/dX = s: the slope channel reads s near the centre,
    0 across rows, and 0 next to missing depth."""
    H, W, z0, s = 60, 80, 1.0, 0.5
    f = feature_focal(H, W)
    u = np.arange(W) - (W - 1) / 2
    # the ray through column u meets the plane where Z = z0 + s * Z * u / f
    z = np.repeat((z0 / (1 - s * u / f))[None], H, 0).astype(np.float32)
    valid = np.ones_like(z, bool)
    valid[10, 40] = False
    sl = surface_slopes(np.where(valid, z, 0), valid)
    assert sl.shape == (2, H, W)
    assert abs(sl[0, 30, 40] - s) < 0.02 and abs(sl[1, 30, 40]) < 1e-6
    assert sl[0, 10, 41] == 0 and sl[0, 10, 39] == 0 and sl[1, 11, 40] == 0


def test_instance_features_measure_metric_size():
    """A 20 x 10 px flat patch at 1 m: the sizes are pixels x z / f, the relief is flat, the window is centred."""
    from tablesim.learn.classify import CHANNELS, CROP, instance_features

    H, W = 120, 160
    depth = np.full((H, W), 1.0, np.float32)
    mask = np.zeros((H, W), bool)
    mask[50:60, 70:90] = True
    rgb = np.full((H, W, 3), 128, np.uint8)
    window, scalars = instance_features(rgb, depth, mask)
    px = 1.0 / feature_focal(H, W)
    assert window.shape == (CHANNELS, CROP, CROP)
    np.testing.assert_allclose(scalars[:4], [1.0, 20 * px, 10 * px, np.sqrt(200) * px], rtol=1e-5)
    # a flat patch: no depth extent; its two in-plane 5-95 % spreads are most of the 19 and 9 pixel-centre spans
    e = scalars[4:] / px
    assert 0.85 * 19 <= e[0] <= 19.01 and 0.85 * 9 <= e[1] <= 9.01 and e[2] < 1e-3
    assert np.abs(window[1]).max() == 0 and np.abs(window[4]).max() == 0  # no relief, no shading
    ys, xs = np.nonzero(window[0] > 0.5)
    assert abs(ys.mean() - (CROP - 1) / 2) < 1 and abs(xs.mean() - (CROP - 1) / 2) < 1
    assert instance_features(rgb, np.zeros_like(depth), mask) is None  # no depth on the instance


def test_training_jitter_moves_the_window_not_the_sizes():
    """The training jitter (a 0-2 px erosion or dilation, a shifted window) perturbs the window the classifier
    sees; the metric sizes stay those of the mask as given: a 2 px dilation onto a background 0.3 m behind would
    stretch the principal extents by centimetres (the gap between a 5 cm cube and a 7 cm box)."""
    import cv2

    from tablesim.learn.classify import instance_features

    depth, mask = _box_frame(150.0, 150.0, 79.5, 59.5)
    rgb = np.full(mask.shape + (3,), 128, np.uint8)
    window, sizes = instance_features(rgb, depth, mask)
    windows = set()
    for seed in range(8):
        w, s = instance_features(rgb, depth, mask, jitter=np.random.default_rng(seed))
        np.testing.assert_array_equal(s, sizes)
        windows.add(w[0].tobytes())
    assert len(windows) > 1  # the windows did move
    grown = cv2.dilate(mask.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    assert instance_features(rgb, depth, grown)[1][4] > sizes[4] + 0.01  # what the jitter would have measured


def cv2_erode(mask, r=2):
    import cv2

    return cv2.erode(mask.astype(np.uint8), np.ones((2 * r + 1,) * 2, np.uint8)) > 0


def _box_frame(fx, fy, cx, cy, H=120, W=160):
    """Depth of a tilted slab seen by the camera (fx, fy, cx, cy): the plane Z = 1 + 0.4 X + 0.2 Y (m) behind
    a 6 x 4 cm window (X in [-0.02, 0.04], Y in [-0.01, 0.03] on the plane), the rest 0.3 m further back."""
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    a, b = (u - cx) / fx, (v - cy) / fy  # ray directions: X = a Z, Y = b Z
    z = 1.0 / (1 - 0.4 * a - 0.2 * b)
    X, Y = a * z, b * z
    mask = (X >= -0.02) & (X < 0.04) & (Y >= -0.01) & (Y < 0.03)
    return np.where(mask, z, z + 0.3).astype(np.float32), mask


def test_features_are_measured_with_the_frame_s_own_camera():
    """The same slab seen by two cameras of other focal lengths (fx != fy) and principal points: its slopes and
    metric sizes read the same with each frame's intrinsics; read with the feature camera's they do not."""
    from tablesim.learn.classify import instance_features
    from tablesim.learn.model import feature_intrinsics

    rgb = np.full((120, 160, 3), 128, np.uint8)
    got = []
    for fx, fy, cx, cy in ((150.0, 120.0, 84.0, 55.0), (230.0, 260.0, 75.0, 66.0)):
        depth, mask = _box_frame(fx, fy, cx, cy)
        valid = np.ones(mask.shape, bool)
        sl = surface_slopes(depth, valid, (fx, fy))
        inner = cv2_erode(mask)
        # dZ/dX of the plane along a row is 0.4 / (1 - 0.2 Y/Z ...) ~ 0.4; down a column ~ 0.2
        assert abs(np.median(sl[0][inner]) - 0.4) < 0.03 and abs(np.median(sl[1][inner]) - 0.2) < 0.03
        _, sizes = instance_features(rgb, depth, mask, intrinsics=(fx, fy, cx, cy))
        got.append(sizes)
        _, blind = instance_features(rgb, depth, mask, intrinsics=feature_intrinsics(120, 160))
        assert abs(blind[1] - sizes[1]) > 0.15 * sizes[1]  # the feature camera's K misreads this frame
    a, b = got
    # box width / height and sqrt(area) (pixels x median depth: the slab's 6 x 4 cm seen at a slant, so within
    # 10 %), and the in-plane principal extents of its back-projected points (5 %)
    np.testing.assert_allclose(a[1:4], b[1:4], rtol=0.1)
    np.testing.assert_allclose(a[4:6], b[4:6], rtol=0.05)
    assert 0.05 < a[4] < 0.075 and 0.03 < a[5] < 0.05


def test_the_context_channel_shows_what_stands_in_front_of_the_instance():
    """A patch at 1 m with a nearer bar (0.9 m) touching its right edge and the table (1.1 m) elsewhere around it:
    the context channel is the relief of the pixels around the mask (negative on the occluder, positive on the
    table, zero on the mask); a 5-channel (legacy) window is the same without it."""
    from tablesim.learn.classify import CHANNELS, LEGACY_CHANNELS, RELIEF, instance_features

    H, W = 120, 160
    depth = np.full((H, W), 1.1, np.float32)
    depth[40:70, 90:100] = 0.9  # the occluder, right of the patch
    mask = np.zeros((H, W), bool)
    mask[45:65, 70:90] = True
    depth[mask] = 1.0
    rgb = np.full((H, W, 3), 128, np.uint8)
    window, _ = instance_features(rgb, depth, mask)
    ctx, on = window[5], window[0] > 0.99
    assert CHANNELS == LEGACY_CHANNELS + 1 and np.abs(ctx[on]).max() == 0
    cols = np.nonzero((window[0] > 0.5).any(0))[0]
    right, left = ctx[:, cols.max() + 2], ctx[:, cols.min() - 2]  # just beside the mask
    assert right.min() == pytest.approx(-0.1 / RELIEF, abs=1e-4)  # in front: 0.1 m nearer
    assert left.max() == pytest.approx(0.1 / RELIEF, abs=1e-4) and left.min() >= 0  # the table behind
    legacy, _ = instance_features(rgb, depth, mask, channels=LEGACY_CHANNELS)
    np.testing.assert_array_equal(legacy, window[:LEGACY_CHANNELS])


def test_a_classifier_saved_before_the_context_channel_still_loads_and_runs(tmp_path):
    from tablesim.learn.checkpoint import build_classifier, save_checkpoint
    from tablesim.learn.classify import LEGACY_CHANNELS, ClassifierConfig, InstanceClassifier, classify_instances

    net = PanopticNet(ModelConfig(num_classes=2, width=RES[0], height=RES[1], **TINY))
    old = InstanceClassifier(ClassifierConfig(num_classes=2, channels=LEGACY_CHANNELS))
    save_checkpoint(tmp_path / "old.pt", net, ["cube", "sphere"], [1, 2], epoch=1, classifier=old)
    data = load_checkpoint(tmp_path / "old.pt", check_classes=False)
    del data["classifier_config"]["channels"]  # as written before the field existed
    got = build_classifier(data, "old.pt")
    assert got.config.channels == LEGACY_CHANNELS
    depth = np.full((RES[1], RES[0]), 1.0, np.float32)
    mask = np.zeros(depth.shape, bool)
    mask[50:60, 70:90] = True
    probs = classify_instances(got, np.full(depth.shape + (3,), 128, np.uint8), depth, [mask])
    assert probs.shape == (1, 2) and np.isclose(probs.sum(), 1)
    data["classifier_config"]["channels"] = 9
    with pytest.raises(AssetError, match="input channels, found 9"):
        build_classifier(data, "old.pt")


def test_epochs_0_keeps_the_init_network_and_fits_a_new_classifier(dataset, tmp_path):
    a = tmp_path / "a.pt"
    train(_cfg(dataset, a, max_steps=2), log=lambda *_: None)  # calibrated on val, no classifier
    before = load_checkpoint(a)
    lines = []
    train(_cfg(dataset, tmp_path / "b.pt", epochs=0, init=str(a), classifier_epochs=1), log=lines.append)
    got = load_checkpoint(tmp_path / "b.pt")
    assert all(torch.equal(got["model"][k], v) for k, v in before["model"].items())  # not even batch-norm stats
    assert got["model_config"]["extra"]["calibration"] == before["model_config"]["extra"]["calibration"]
    assert "classifier" in got and len(got["classifier_history"]) == 1
    assert not any(t.startswith("epoch ") or t.startswith("grouping calibrated") for t in lines)
    from tablesim.learn.checkpoint import build_classifier, save_checkpoint
    from tablesim.learn.classify import CHANNELS, LEGACY_CHANNELS, ClassifierConfig, InstanceClassifier

    assert build_classifier(got).config.channels == CHANNELS  # a new classifier: today's inputs
    # fine-tuning (--init, epochs >= 1) keeps the init classifier's layout, a legacy one too, and starts from it
    legacy = InstanceClassifier(ClassifierConfig(num_classes=10, channels=LEGACY_CHANNELS))
    net = PanopticNet(ModelConfig.from_dict(before["model_config"]))
    net.load_state_dict(before["model"])
    save_checkpoint(tmp_path / "old.pt", net, before["class_names"], before["category_ids"], 1, classifier=legacy)
    train(_cfg(dataset, tmp_path / "d.pt", max_steps=1, init=str(tmp_path / "old.pt"), classifier_epochs=1,
               val_split=None), log=lambda *_: None)
    assert build_classifier(load_checkpoint(tmp_path / "d.pt")).config.channels == LEGACY_CHANNELS
    with pytest.raises(ConfigError, match="--epochs >= 1"):
        _cfg(dataset, tmp_path / "c.pt", epochs=0)  # without --init there is no network to keep
    with pytest.raises(ConfigError, match="--classifier-epochs >= 1 with --epochs 0"):
        _cfg(dataset, tmp_path / "c.pt", epochs=0, init=str(a), classifier_epochs=0)


def test_the_classifier_s_window_and_widths_are_options(dataset, tmp_path, monkeypatch):
    from tablesim.learn import classify
    from tablesim.learn.checkpoint import build_classifier

    out = tmp_path / "a.pt"
    train(_cfg(dataset, out, max_steps=1, val_split=None, classifier_epochs=1), log=lambda *_: None)
    first = build_classifier(load_checkpoint(out)).config
    assert (first.crop, first.widths) == (32, (16, 32, 64))  # the defaults
    lines, crops = [], []  # --resume with another shape: the network is kept, its classifier fit again in that shape
    collect = classify.collect_crops
    monkeypatch.setattr(classify, "collect_crops", lambda *a, **k: crops.append(k.get("crop")) or collect(*a, **k))
    train(_cfg(dataset, out, max_steps=1, val_split=None, classifier_epochs=1,
               classifier={"crop": 24, "widths": (8, 16)}), resume=True, log=lines.append)
    got = build_classifier(load_checkpoint(out))
    assert (got.config.crop, got.config.widths) == (24, (8, 16)) and not any(t.startswith("epoch ") for t in lines)
    assert [m.out_channels for m in got.features if isinstance(m, torch.nn.Conv2d)] == [8, 8, 16, 16]
    assert crops and set(crops) == {24}  # its training crops are cut at its window
    ds = SegmentationDataset(dataset, "train", RES, "none", cache=True)
    rgb, depth, inst, _ = ds.load(0)
    window, _ = classify.instance_features(rgb, depth, inst == 1, got.config.crop)
    assert window.shape[1:] == (24, 24)
    lines.clear()  # the same shape again: nothing to do
    train(_cfg(dataset, out, max_steps=1, val_split=None, classifier_epochs=1,
               classifier={"crop": 24, "widths": (8, 16)}), resume=True, log=lines.append)
    assert not any(t.startswith("classifier epoch") for t in lines)
    # one field asked for on --resume: the others stay as the run's classifier had them, not the defaults
    train(_cfg(dataset, out, max_steps=1, val_split=None, classifier_epochs=1, classifier={"sizes": "branch"}),
          resume=True, log=lambda *_: None)
    got = build_classifier(load_checkpoint(out)).config
    assert (got.crop, got.widths, got.sizes) == (24, (8, 16), "branch")
    train(_cfg(dataset, out, max_steps=1, val_split=None, classifier_epochs=1, classifier={"crop": 20}),
          resume=True, log=lambda *_: None)
    got = build_classifier(load_checkpoint(out)).config
    assert (got.crop, got.widths, got.sizes) == (20, (8, 16), "branch")
    with pytest.raises(ConfigError, match="--classifier-crop >= 8 px"):
        _cfg(dataset, out, classifier={"crop": 4})
    with pytest.raises(ConfigError, match="--classifier-widths of positive"):
        _cfg(dataset, out, classifier={"widths": ()})
    from tablesim.learn.cli import parse_widths

    assert parse_widths("32,64,128") == (32, 64, 128)
    with pytest.raises(ConfigError, match="comma-separated integers"):
        parse_widths("32;64")


def _size_crops(n: int, seed: int):
    """``n`` synthetic classifier crops of two classes whose windows are alike (noise on one square mask) and
    whose largest principal extent differs by 8 mm, as the 5 cm cube's (6.0 cm) and the box_small's (6.8 cm)."""
    from tablesim.learn.classify import CHANNELS, CROP, SCALARS

    rng = np.random.default_rng(seed)
    win = rng.normal(0, 0.3, (n, CHANNELS, CROP, CROP)).astype(np.float32)
    win[:, 0] = 0
    win[:, 0, 6:26, 6:26] = 1
    lab = rng.integers(0, 2, n)
    sca = np.tile(np.array([1.0, 0.07, 0.07, 0.06, 0.06, 0.05, 0.03, 0.0], np.float32), (n, 1))  # seen whole
    sca[:, 4] = np.where(lab == 1, 0.068, 0.060)
    sca[:, 1:SCALARS] += rng.normal(0, 0.0012, (n, SCALARS - 1))
    sca = np.concatenate([sca, sca[:, 4:7]], 1)  # the eroded-mask extents: here the plain ones
    return win, sca.astype(np.float32), lab.astype(np.int64)


def test_the_cut_share_of_an_outline_counts_occluders_and_the_frame_edge_only():
    from tablesim.learn.classify import SCALAR_INPUTS, SCALARS, instance_features

    rgb = np.full((60, 80, 3), 128, np.uint8)
    depth = np.full((60, 80), 1.0, np.float32)
    mask = np.zeros(depth.shape, bool)
    mask[20:40, 20:40] = True

    def share(d, m):
        sizes = instance_features(rgb, d, m, extended=True)[1]
        assert sizes.shape == (SCALAR_INPUTS,)
        return float(sizes[SCALARS])  # after the plain sizes

    assert share(depth, mask) == 0  # seen whole on a plane
    behind = depth.copy()
    behind[15:45, 40:50] = 1.2  # something farther beside it: the outline there is its own
    assert share(behind, mask) == 0
    front = depth.copy()
    front[15:45, 40:50] = 0.9  # 10 cm nearer on its right: one side of four is hidden
    assert 0.2 < share(front, mask) < 0.35
    top = np.zeros(depth.shape, bool)
    top[0:20, 20:40] = True  # cut by the frame's top edge
    assert 0.2 < share(depth, top) < 0.35
    corner = np.zeros(depth.shape, bool)
    corner[40:60, 60:80] = True  # by two edges
    assert 0.45 < share(depth, corner) < 0.6


def test_the_eroded_extents_do_not_see_a_mask_grown_onto_the_background():
    import cv2

    from tablesim.learn.classify import eroded_extents, principal_extents

    depth = np.full((120, 160), 1.5, np.float32)  # the background, 50 cm behind
    depth[53:68, 68:93] = 1.0  # a 5 x 3 cm face at 1 m (500 px focal length: 25 x 15 px)
    true = depth < 1.2
    grown = cv2.dilate(true.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0  # 1 px onto the background
    f, centre = (500.0, 500.0), (60.0, 80.0)
    plain, plain_grown = principal_extents(depth, true, f, centre), principal_extents(depth, grown, f, centre)
    eroded = eroded_extents(depth, grown, f, centre)
    assert plain_grown[0] > plain[0] + 0.05  # the background's pixels stretch the plain extents
    np.testing.assert_allclose(eroded[:2], plain[:2], atol=0.006)  # the eroded ones: within the grown outline
    np.testing.assert_allclose(eroded_extents(depth, true, f, centre)[:2], plain[:2], atol=0.004)


def test_the_size_branch_tells_classes_apart_by_size_alone(monkeypatch):
    from types import SimpleNamespace

    from tablesim.learn import classify
    from tablesim.learn.classify import ClassifierConfig, InstanceClassifier, accuracy, train_classifier

    monkeypatch.setattr(classify, "collect_crops", lambda ds, epoch, seed, **k: _size_crops(256, 100 + epoch))
    test = _size_crops(400, 7)
    model, _ = train_classifier(SimpleNamespace(seed=0), None, 2, epochs=12, seed=0, device="cpu", batch_size=32,
                                config=ClassifierConfig(num_classes=2, sizes="branch"), log=lambda *_: None)
    got = accuracy(model, *test)
    assert got >= 0.95, got  # 8 mm apart, 1.2 mm noise: the sizes alone say which
    model = InstanceClassifier(ClassifierConfig(num_classes=2, sizes="branch")).eval()
    w, s = torch.from_numpy(test[0][:5]), torch.from_numpy(test[1][:5])
    joint, by_size = model.parts(w, s)
    torch.testing.assert_close(model(w, s), joint + by_size)  # the output: the sum of the two experts
    assert ClassifierConfig.from_dict({"num_classes": 2}).sizes == "concat"  # saved before the field: as then
    with pytest.raises(ValueError, match="sizes concat or branch"):
        ClassifierConfig.from_dict({"num_classes": 2, "sizes": "both"})
    with pytest.raises(ConfigError, match="--classifier-sizes concat or branch"):
        _cfg("data", "x.pt", classifier={"sizes": "both"})


def test_classifier_fits_the_training_instances(dataset):
    from tablesim.learn.classify import accuracy, collect_crops, train_classifier

    ds = SegmentationDataset(dataset, "train", RES, "none", cache=True)
    model, hist = train_classifier(ds, None, len(ds.classes), epochs=30, seed=0, device="cpu", batch_size=16,
                                   lr=3e-3, jitter=False, log=lambda *_: None)
    crops = collect_crops(ds, 0, 0, jitter=False)
    assert len(crops[2]) >= 20 and len(hist) == 30
    assert hist[-1]["train_loss"] < 0.5 * hist[0]["train_loss"]
    assert accuracy(model, *crops) >= 0.9
    kw = dict(epochs=1, seed=1, device="cpu", batch_size=16, lr=1e-12, jitter=False, log=lambda *_: None)
    tuned, _ = train_classifier(ds, None, len(ds.classes), start=model, **kw)  # --init: it starts from `model`
    fresh, _ = train_classifier(ds, None, len(ds.classes), **kw)
    assert accuracy(tuned, *crops) >= 0.9 > accuracy(fresh, *crops)


class _TruthNet(torch.nn.Module):
    """A stand-in network whose heads are an image's exact targets (the instance map is looked up by input)."""

    def __init__(self, ds, cfg):
        super().__init__()
        self.config, self.heads = cfg, {}
        for k in range(len(ds)):
            rgb, depth, inst, classes = ds.load(k)
            key = torch.from_numpy(prepare_input(rgb, depth)).sum().item()
            t = build_targets(inst, classes, cfg.centre_sigma)
            sem = torch.nn.functional.one_hot(torch.from_numpy(t.semantic), cfg.num_classes + 1).permute(2, 0, 1)
            self.heads[key] = {"semantic": 20.0 * sem[None].float(), "centre": torch.from_numpy(t.centre)[None, None],
                               "offset": torch.from_numpy(t.offset)[None]}

    def forward(self, x):
        return self.heads[x.sum().item()]


def test_network_instances_are_the_imperfect_ones_labelled_by_their_ground_truth(dataset):
    from tablesim.learn.classify import collect_crops, network_instances

    ds = SegmentationDataset(dataset, "train", RES, "none", cache=True)
    cfg = ModelConfig(num_classes=len(ds.classes), width=RES[0], height=RES[1], min_pixels=1, largest_component=False,
                      depth_step=0.0)
    net = _TruthNet(ds, cfg)
    assert network_instances(net, ds, "cpu") == []  # perfect masks: the ground-truth crops already cover them
    found = network_instances(net, ds, "cpu", iou_range=(0.3, 1.01))
    n_gt = sum(int(len(ds.load(k)[3])) for k in range(len(ds)))
    assert len(found) >= 0.8 * n_gt
    for k, mask, label in found:
        _, _, inst, classes = ds.load(k)
        ids = np.unique(inst[mask])
        assert len(ids) == 1 and label == classes[ids[0] - 1] - 1
        np.testing.assert_array_equal(mask, inst == ids[0])
    crops = collect_crops(ds, 0, 0, jitter=False)
    with_extra = collect_crops(ds, 0, 0, jitter=False, extra=found)
    expected = [label for _, m, label in found if m.sum() >= 6]  # collect_crops' min_pixels
    assert len(with_extra[2]) == len(crops[2]) + len(expected)
    np.testing.assert_array_equal(with_extra[2][len(crops[2]):], expected)


def test_evaluate_takes_a_trained_checkpoint(dataset, tmp_path):
    from tablesim.eval.harness import EvalConfig, evaluate
    from tablesim.perception import stages

    out = tmp_path / "m.pt"
    train(_cfg(dataset, out, max_steps=2, val_split=None, classifier_epochs=1), log=lambda *_: None)
    assert stages.build("segmenter", "learned", checkpoint=out).path == out
    with pytest.raises(ConfigError, match="checkpoint is for the learned segmenter"):
        stages.build("segmenter", "gt", checkpoint=out)
    report = evaluate(EvalConfig(data=str(dataset), split="val", segmenter="learned", checkpoint=str(out)),
                      tmp_path / "ev", workers=1, show_progress=False)
    assert report["config"]["checkpoint"] == str(out) and report["segmentation"]["n_gt"] > 0
    assert f"checkpoint `{out}`" in (tmp_path / "ev" / "report.md").read_text()


def test_depth_continuous_part_cuts_masks_at_depth_jumps():
    from tablesim.learn.model import depth_continuous_part

    h, w = 30, 40
    yy, xx = np.mgrid[0:h, 0:w]
    depth = 1.0 + 0.02 * xx  # a steep but continuous ramp: 2 cm per pixel
    depth[:, 25:] -= 0.3  # a thing 30 cm nearer on the right (the gripper holding the object)
    depth[5, 10] = 0.0  # a pixel without depth joins its neighbours
    mask = (yy >= 5) & (yy < 20) & (xx >= 5) & (xx < 32)
    kept = depth_continuous_part(mask, depth, 0.04, at=(10, 10))
    np.testing.assert_array_equal(kept, mask & (xx < 25))
    np.testing.assert_array_equal(depth_continuous_part(mask, depth, 0.04, at=(10, 30)), mask & (xx >= 25))
    np.testing.assert_array_equal(depth_continuous_part(mask, depth, 0.04), kept)  # no peak inside: the largest
    np.testing.assert_array_equal(depth_continuous_part(mask, depth, 0.5, at=(10, 10)), mask)  # no jump that big
    # a step under the ramp's: each column alone, but the pixel without depth bridges its neighbours' columns
    np.testing.assert_array_equal(depth_continuous_part(mask, depth, 0.015, at=(10, 10)), mask & (abs(xx - 10) <= 1))
    np.testing.assert_array_equal(depth_continuous_part(mask, depth, 0.015, at=(10, 20)), mask & (xx == 20))

    # in the grouping: the part beyond the jump leaves the instance and becomes one of its own
    sem = torch.zeros(2, h, w)
    sem[1][torch.from_numpy(mask)] = 1.0
    sem[0] = 1.0 - sem[1]
    centre = torch.zeros(h, w)
    centre[12, 15] = 1.0
    offset = torch.stack([12.0 - torch.from_numpy(yy).float(), 15.0 - torch.from_numpy(xx).float()]) * sem[1]
    cfg = ModelConfig(num_classes=1, width=48, height=32, centre_threshold=0.5, orphan_pixels=24)
    masks = [i.mask for i in group_instances(sem, centre, offset, cfg, depth=depth.astype(np.float32))]
    assert len(masks) == 2
    np.testing.assert_array_equal(masks[0], mask & (xx < 25))
    np.testing.assert_array_equal(masks[1], mask & (xx >= 25))
    assert len(group_instances(sem, centre, offset, cfg)) == 1  # without depth: one instance


def test_largest_component_drops_stray_pixels():
    from tablesim.learn.model import largest_component

    m = np.zeros((20, 30), bool)
    m[2:10, 2:12] = True  # the object
    m[15:17, 25:27] = True  # strays elsewhere
    m[18, 5] = True
    np.testing.assert_array_equal(largest_component(m), m & (np.arange(20)[:, None] < 12))
    one = np.zeros((5, 5), bool)
    one[1:3, 1:3] = True
    np.testing.assert_array_equal(largest_component(one), one)


def test_grouping_keeps_the_peaks_part_and_recovers_left_over_objects():
    """An instance keeps its connected part that holds its peak, even where strays outnumber it; a small object
    whose own peak was too weak, so its pixels went to a neighbour's peak and were cut off there, comes back as
    an instance of its own (as do the strays)."""
    h, w = 40, 60
    big, small, peaked, strays = (np.zeros((h, w), bool) for _ in range(4))
    big[5:25, 5:25] = True  # class 1, 400 px, peak (15, 15)
    peaked[30:36, 7:13] = True  # class 2, 36 px, peak (33, 10)
    strays[2:12, 48:58] = True  # class 2, 100 px whose offsets point at (33, 10)
    small[30:36, 40:46] = True  # class 2, 36 px, peak under the threshold, offsets pointing at (15, 15)
    sem = torch.zeros(3, h, w)
    sem[0] = 1.0
    centre, offset = torch.zeros(h, w), torch.zeros(2, h, w)
    yy, xx = torch.meshgrid(torch.arange(h).float(), torch.arange(w).float(), indexing="ij")
    for m, k, (cy, cx) in ((big, 1, (15, 15)), (peaked, 2, (33, 10)), (strays, 2, (33, 10)), (small, 2, (15, 15))):
        t = torch.from_numpy(m)
        sem[0][t], sem[k][t] = 0.0, 1.0
        offset[0][t], offset[1][t] = cy - yy[t], cx - xx[t]
    centre[15, 15], centre[33, 10], centre[33, 43] = 1.0, 0.8, 0.05
    cfg = ModelConfig(num_classes=2, width=64, height=40, centre_threshold=0.1, min_pixels=4, orphan_pixels=24)
    found = group_instances(sem, centre, offset, cfg)
    assert len(found) == 4
    for m, k, peak in ((big, 1, 1.0), (peaked, 2, 0.8), (strays, 2, 0.0), (small, 2, 0.05)):
        f = [f for f in found if np.array_equal(f.mask, m)]
        assert len(f) == 1 and f[0].class_index == k and f[0].peak == pytest.approx(peak)
    off = group_instances(sem, centre, offset, replace(cfg, orphan_pixels=0))
    assert sorted(int(f.mask.sum()) for f in off) == [36, 400]
    no_peaks = group_instances(sem, torch.zeros(h, w), offset, cfg)  # every object is left over
    assert sorted(int(f.mask.sum()) for f in no_peaks) == [36, 36, 100, 400]
    assert all(f.peak == 0.0 for f in no_peaks)


def _touching_pair(weak_peak: float = 0.05):
    """Heads of two touching squares of one class (A 40x40 at rows 10-49, cols 0-39; B 30x30 at rows 15-44,
    cols 40-69) whose pixels vote for their own centres; A's peak 1.0, B's ``weak_peak``. -> sem, centre,
    offset, (A, B) masks."""
    h, w = 64, 80
    a, b = np.zeros((h, w), bool), np.zeros((h, w), bool)
    a[10:50, 0:40], b[15:45, 40:70] = True, True
    sem = torch.zeros(2, h, w)
    sem[0] = 1.0
    centre, offset = torch.zeros(h, w), torch.zeros(2, h, w)
    yy, xx = torch.meshgrid(torch.arange(h).float(), torch.arange(w).float(), indexing="ij")
    for m, (cy, cx), peak in ((a, (29, 19), 1.0), (b, (29, 54), weak_peak)):
        t = torch.from_numpy(m)
        sem[0][t], sem[1][t] = 0.0, 1.0
        offset[0][t], offset[1][t] = cy - yy[t], cx - xx[t]
        centre[cy, cx] = peak
    return sem, centre, offset, (a, b)


def test_pixels_voting_for_another_centre_leave_the_instance():
    """Two touching objects whose second peak is too weak: without the vote radius the first instance takes
    both; with it, the second object's pixels (voting 35 px away) leave and come back as an instance of their
    own. Left-over foreground whose votes disagree is dropped, not made an object."""
    sem, centre, offset, (a, b) = _touching_pair()
    cfg = ModelConfig(num_classes=1, width=80, height=64, centre_threshold=0.1, orphan_pixels=24)
    merged = group_instances(sem, centre, offset, cfg)
    assert len(merged) == 1 and np.array_equal(merged[0].mask, a | b)
    found = group_instances(sem, centre, offset, replace(cfg, vote_radius=12.0))
    assert len(found) == 2
    np.testing.assert_array_equal(found[0].mask, a)
    np.testing.assert_array_equal(found[1].mask, b)
    assert found[0].peak == pytest.approx(1.0) and found[1].peak == pytest.approx(0.05)
    # a radius above the two centres' distance (or the instance's own size, x vote_radius_rel) keeps them one
    assert len(group_instances(sem, centre, offset, replace(cfg, vote_radius=40.0))) == 1
    assert len(group_instances(sem, centre, offset, replace(cfg, vote_radius=12.0, vote_radius_rel=1.5))) == 1

    # B's votes scattered over the frame: it leaves A (most vote far away) but is no object of its own
    rng = np.random.default_rng(0)
    t = torch.from_numpy(b)
    offset[0][t] = torch.from_numpy(rng.uniform(-60, 60, int(b.sum())).astype(np.float32))
    offset[1][t] = torch.from_numpy(rng.uniform(-60, 60, int(b.sum())).astype(np.float32))
    scattered = group_instances(sem, centre, offset, replace(cfg, vote_radius=12.0))
    assert len(scattered) == 1 and not (scattered[0].mask & b).sum() > 0.5 * b.sum()
    assert votes_agree(np.array([[10.0, 10.0]] * 50 + [[40.0, 40.0]] * 10), 0.1)
    assert not votes_agree(rng.uniform(0, 100, (60, 2)), 0.6) and not votes_agree(np.zeros((0, 2)), 0.6)
    with pytest.raises(ConfigError, match="vote_radius"):
        ModelConfig(vote_radius=-1.0)


def test_calibration_takes_a_vote_radius_only_where_it_finds_more(monkeypatch):
    """The grid's NMS kernel and threshold first; then a vote radius when it finds more objects at no lower F1
    (two touching objects, one weak peak), none where it changes nothing (both peaks found; the radius taken
    by the first call is reset)."""
    class Frames:  # the SegmentationDataset calls calibrate_grouping makes
        def __init__(self, heads):
            self.heads = heads

        def __len__(self):
            return len(self.heads)

        def load(self, k):
            sem, _, _, (a, b) = self.heads[k]
            inst = a.astype(np.uint16) + 2 * b.astype(np.uint16)
            return np.zeros(a.shape + (3,), np.uint8), np.ones(a.shape, np.float32), inst, [1, 1]

        def intrinsics(self, k):
            return k  # the frame's index: the stub network below reads it

    heads = [_touching_pair()]
    monkeypatch.setattr(train_module, "image_heads", lambda net, rgb, depth, device, k: heads[k][:3])
    net = PanopticNet(ModelConfig(num_classes=1, width=80, height=64, orphan_pixels=24))
    cal = train_module.calibrate_grouping(net, Frames(heads), "cpu")
    assert cal["vote_radius"] == net.config.vote_radius > 0 and cal["detection_rate"] == 1.0
    assert len(cal["grid"]) == 8 + 4 and min(r["detection_rate"] for r in cal["grid"][:8]) == 0.5

    heads[0] = _touching_pair(weak_peak=0.5)  # both peaks found: the vote radius has nothing to add
    cal = train_module.calibrate_grouping(net, Frames(heads), "cpu")
    assert cal["vote_radius"] == net.config.vote_radius == 0.0 and cal["detection_rate"] == 1.0


def test_split_halves_of_one_surface_are_merged(monkeypatch):
    """Two touching instances are joined when the classifier is surer of their union and the surface runs on
    across their border; not when one stands in front of the other, nor when they do not touch."""
    import tablesim.learn.classify as C

    def fake_classify(model, rgb, depth, masks, intrinsics=None):  # sure of anything of 200 px or more, unsure of less
        return np.array([[0.99, 0.01] if m.sum() >= 200 else [0.6, 0.4] for m in masks])

    monkeypatch.setattr(C, "classify_instances", fake_classify)
    depth = np.full((40, 60), 1.0, np.float32)
    a, b, far = (np.zeros((40, 60), bool) for _ in range(3))
    a[10:20, 10:20], b[10:20, 20:30], far[30:35, 50:55] = True, True, True
    rgb = np.zeros((40, 60, 3), np.uint8)
    probs = fake_classify(None, rgb, depth, [a, b, far])
    assert C.border_depth_step(depth, a, b) == 0 and C.border_depth_step(depth, a, far) == np.inf
    masks, p, groups = C.merge_splits(None, rgb, depth, [a, b, far], probs)
    assert sorted(map(sorted, groups)) == [[0, 1], [2]]
    np.testing.assert_array_equal(masks[groups.index([0, 1])], a | b)
    assert p.shape == (2, 2)
    stepped = depth.copy()
    stepped[b] = 1.05  # b is 5 cm behind a: two objects
    assert C.border_depth_step(stepped, a, b) == pytest.approx(0.05, abs=1e-6)
    _, _, groups = C.merge_splits(None, rgb, stepped, [a, b, far], probs)
    assert groups == [[0], [1], [2]]


def test_training_catalog_of_one_or_several_datasets(tmp_path):
    from tablesim.catalog import load_catalog
    from tablesim.learn.train import training_catalog

    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    builtin = load_catalog()
    assert training_catalog(str(a)) is builtin  # no manifest: the built-in catalog
    assert training_catalog([str(a), str(b)]) is builtin  # the CLI passes --data as a list


def test_a_zoom_dataset_reads_each_image_around_its_objects(dataset):
    """Zoom views: the objects' window at up to ``fine_scale`` (2 network px per frame px here), each object's
    pose projected with the view's intrinsics onto its own pixels, and training windows at seeded random scales."""
    from tablesim.dataset.reader import DatasetReader

    zoom = ModelConfig(width=RES[0], height=RES[1], zoom=True, fine_scale=2.0, view_margin=4, train_scales=(0.5, 2.0))
    ds = SegmentationDataset(dataset, "train", RES, "none", zoom=zoom)
    plain = SegmentationDataset(dataset, "train", RES, "none")
    split = DatasetReader(dataset).split("train")
    checked = 0
    for k in range(len(ds)):
        rgb, depth, inst, classes = ds.load(k)
        assert rgb.shape == (RES[1], RES[0], 3) and inst.shape == (RES[1], RES[0])
        view = ds.view(k)
        _, _, frame_inst, _ = plain.load(k)
        assert view.scale >= 1.0 - 1e-9  # never coarser than the whole frame: the objects fit at 1:1 or more
        fx, fy, cx, cy = ds.intrinsics(k)
        for g in split[k].gts:
            n_frame = int((frame_inst == g.instance_id).sum())
            if g.visib_fract < 0.8 or n_frame < 20:
                continue
            X, Y, Z = g.T_cam_obj[:3, 3]
            u, v = fx * X / Z + cx, fy * Y / Z + cy
            ys, xs = np.nonzero(inst == g.instance_id)
            assert xs.min() - 2 <= u <= xs.max() + 2 and ys.min() - 2 <= v <= ys.max() + 2
            assert len(ys) == pytest.approx(n_frame * view.scale**2, rel=0.35)  # area grows with the scale
            checked += 1
    assert checked >= 5
    ds.set_epoch(0)
    first = [ds.view(k, np.random.default_rng(k)) for k in range(len(ds))]
    x, y = ds[1], SegmentationDataset(dataset, "train", RES, "none", zoom=zoom)[1]
    assert all(torch.equal(x[k], y[k]) for k in x)
    assert len({round(v.scale, 3) for v in first}) > 1


def test_a_zoom_segmenter_finds_the_objects_coarsely_and_reads_them_magnified(dataset, tmp_path, monkeypatch):
    """Two passes: the coarse one over the whole frame, the fine one over the found objects' window at the
    checkpoint's fine scale; masks come back at the frame's resolution where the object is; no object, no pass 2."""
    import tablesim.learn.model as M
    from tablesim.perception.learned import LearnedSegmenter

    out = tmp_path / "zoom.pt"
    train(_cfg(dataset, out, limit=4, val_limit=2, max_steps=1,
               model={**TINY, "zoom": True, "fine_scale": 2.0, "view_margin": 4}), log=lambda *_: None)
    seg = LearnedSegmenter(out)
    assert seg.config.zoom and seg.config.fine_scale == 2.0
    calls = []

    def red_square_heads(net, rgb, depth, device="cpu", intrinsics=None):  # a perfect network for red squares
        calls.append(rgb.shape[:2])
        h, w = depth.shape
        red = torch.from_numpy((rgb[..., 0] > 200) & (rgb[..., 1] < 60))
        sem = torch.zeros(seg.config.num_classes + 1, h, w)
        sem[0], sem[3] = (~red).float(), red.float()
        centre, offset = torch.zeros(h, w), torch.zeros(2, h, w)
        if red.any():
            ys, xs = torch.nonzero(red, as_tuple=True)
            cy, cx = int(ys.float().mean().round()), int(xs.float().mean().round())
            centre[cy, cx] = 1.0
            offset[0, ys, xs], offset[1, ys, xs] = (cy - ys).float(), (cx - xs).float()
        return sem, centre, offset

    monkeypatch.setattr(M, "image_heads", red_square_heads)
    rgb = np.full((120, 160, 3), 128, np.uint8)
    depth = np.full((120, 160), 1.0, np.float32)
    assert seg(rgb, depth) == [] and len(calls) == 1  # nothing in the coarse pass: no fine pass
    rgb[70:82, 100:114] = (255, 0, 0)
    calls.clear()
    found = seg(rgb, depth)
    truth = np.zeros((120, 160), bool)
    truth[70:82, 100:114] = True
    assert len(calls) == 2 and calls[0][0] < 120 / 2 and calls[1][0] >= 2 * (12 + 8)  # coarse, then magnified
    assert len(found) == 1 and found[0].mask.shape == (120, 160) and _iou(found[0].mask, truth) > 0.9
