"""The shipped learned segmenter (assets/models/segmenter.pt) on freshly rendered scenes of seeds its training
data never used: it finds the objects by shape (hues are random per scene) with full-resolution masks."""

import numpy as np
import pytest

pytest.importorskip("torch")

from tablesim import metrics  # noqa: E402
from tablesim.perception.learned import LearnedSegmenter, default_checkpoint  # noqa: E402

# the training data used seeds 101 (clutter) and 102 (thesis); these scenes come from seed 9001
SEED = 9001


@pytest.fixture(scope="module")
def segmenter():
    if not default_checkpoint().is_file():
        pytest.fail(f"the shipped checkpoint {default_checkpoint()} is missing (see the README: Training the "
                    "learned segmenter)")
    return LearnedSegmenter()


@pytest.fixture(scope="module")
def frames():
    from tablesim.presets import load_preset
    from tablesim.render import Renderer
    from tablesim.scene import sample_scene
    from tablesim.seeding import sample_rng

    out = []
    with Renderer(640, 480) as r:
        for k, preset in enumerate(["thesis", "clutter"] * 3):
            scene = sample_scene(load_preset(preset), sample_rng(SEED, k))
            out.append(r.render(scene, amodal=False))
    return out


def test_shipped_model_detects_objects_of_unseen_scenes(segmenter, frames):
    n_gt = n_matched = n_wrong = 0
    ious = []
    for f in frames:
        ids = [o.instance_id for o in f.objects if (f.instances == o.instance_id).sum() >= 50]
        gts = [f.instances == i for i in ids]
        labels = [f.object(i).label for i in ids]
        dets = segmenter(f.rgb, f.depth, f.camera)
        assert all(d.mask.shape == f.depth.shape and d.mask.dtype == bool for d in dets)
        m = metrics.match_detections(gts, labels, [d.mask for d in dets], [d.label for d in dets],
                                     [d.score for d in dets])
        n_gt, n_matched, n_wrong = n_gt + m.n_gt, n_matched + m.n_matched, n_wrong + m.n_wrong_class
        ious += [float(x) for x, j in zip(m.gt_iou, m.gt_to_det) if j >= 0]
    assert n_gt >= 20
    assert n_matched / n_gt >= 0.9, (n_matched, n_gt)
    assert n_wrong / max(1, n_matched) <= 0.1
    assert np.mean(ious) >= 0.8


def test_shipped_model_is_small_and_knows_the_catalog(segmenter):
    from tablesim.catalog import load_catalog

    assert default_checkpoint().stat().st_size < 20e6
    assert segmenter.class_names == load_catalog().names


def test_last_probs_are_the_classifier_rows_of_the_returned_detections(segmenter, frames):
    f = frames[1]
    dets = segmenter(f.rgb, f.depth, f.camera)
    assert dets and len(segmenter.last_probs) == len(dets)
    for d, p in zip(dets, segmenter.last_probs):
        assert p.shape == (len(segmenter.class_names),)
        assert abs(float(p.sum()) - 1.0) < 1e-4
        assert segmenter.class_names[int(p.argmax())] == d.label
        assert d.score <= float(p.max()) + 1e-6  # score = centre peak (<= 1) x the class probability
    empty = segmenter(np.zeros_like(f.rgb), np.zeros_like(f.depth), f.camera)  # a call resets them
    assert len(segmenter.last_probs) == len(empty)
