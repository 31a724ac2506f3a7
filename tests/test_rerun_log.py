"""rerun recordings: what ``tablesim view`` / ``--rrd`` write is read back by rerun's own reader
(``rerun.chunk.RrdReader``), with the expected entity paths and the logged values equal to the data's."""

from __future__ import annotations

import csv
import sys

import numpy as np
import pytest

from tablesim.catalog import load_catalog
from tablesim.cli import main
from tablesim.dataset.reader import DatasetReader, Sample
from tablesim.errors import ConfigError
from tablesim.frame import Truth
from tablesim.geometry import Camera, CameraIntrinsics, make_pose, rot_z
from tablesim.perception.types import Estimate, PoseEstimate
from tablesim.rerun_log import (
    CAMERA,
    ERRORS,
    IMAGE,
    TRACKS,
    TRAILS,
    TRUTH,
    RerunLog,
    class_image,
    entity_part,
    log_estimates,
    log_sample,
    log_track_step,
    open_stream,
)
from tablesim.viz import palette

from conftest import small_dataset

RrdReader = pytest.importorskip("rerun.chunk").RrdReader


def read_rrd(path) -> dict:
    """entity path (without the leading /) -> list of rows ``{column: value}`` (components and timelines), in
    file order, read by rerun's own reader."""
    out: dict = {}
    (store,) = RrdReader(path).recordings()
    assert len(RrdReader(path).store(store=store)) > 0  # a complete file: store() needs the footer
    for chunk in RrdReader(path).stream(store=store):
        batch = chunk.to_record_batch()
        table = batch.drop_columns([n for n in ("log_time", "rerun.controls.RowId") if n in batch.schema.names])
        table = table.to_pylist()
        out.setdefault(chunk.entity_path.lstrip("/"), []).extend(table)
    return out


def component(rows, name: str, **at):
    """The values of component ``name`` in ``rows`` at the timeline values ``at`` (e.g. ``image=3``)."""
    return [r[name] for r in rows if r.get(name) is not None and all(r.get(k) == v for k, v in at.items())]


def image_array(buffer, fmt, dtype) -> np.ndarray:
    return np.frombuffer(bytes(buffer[0]), dtype).reshape(fmt[0]["height"], fmt[0]["width"], -1).squeeze()


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return small_dataset(tmp_path_factory, "rerunds", num=2, preset="thesis", seed=3, split="train=0.5,val=0.5")


@pytest.fixture(scope="module")
def viewed(dataset, tmp_path_factory):
    rrd = tmp_path_factory.mktemp("rrd") / "view.rrd"
    assert main(["view", str(dataset), "--rrd", str(rrd)]) == 0
    return read_rrd(rrd)


def test_view_writes_every_sample_with_its_camera_images_and_objects(dataset, viewed):
    reader = DatasetReader(dataset)
    samples = [s for name in reader.splits for s in reader.split(name)]
    assert len(samples) == 2
    for name in ("rgb", "depth", "segmentation"):
        assert sorted(r["image"] for r in viewed[f"{IMAGE}/{name}"]) == sorted(s.image_id for s in samples)
    for s in samples:
        (rgb_buf,), (rgb_fmt,) = component(viewed[f"{IMAGE}/rgb"], "Image:buffer", image=s.image_id), \
            component(viewed[f"{IMAGE}/rgb"], "Image:format", image=s.image_id)
        assert np.array_equal(image_array(rgb_buf, rgb_fmt, np.uint8), s.rgb)
        (buf,), (fmt,) = component(viewed[f"{IMAGE}/depth"], "DepthImage:buffer", image=s.image_id), \
            component(viewed[f"{IMAGE}/depth"], "DepthImage:format", image=s.image_id)
        assert np.array_equal(image_array(buf, fmt, np.float32), s.depth)  # metres, exactly
        assert component(viewed[f"{IMAGE}/depth"], "DepthImage:meter", image=s.image_id) == [[1.0]]
        (seg,), (seg_fmt,) = component(viewed[f"{IMAGE}/segmentation"], "SegmentationImage:buffer",
                                       image=s.image_id), \
            component(viewed[f"{IMAGE}/segmentation"], "SegmentationImage:format", image=s.image_id)
        classes = image_array(seg, seg_fmt, np.uint8)
        assert np.array_equal(classes, class_image(s.depth.shape, s.gts)) and classes.max() > 0
        (K,) = component(viewed[IMAGE], "Pinhole:image_from_camera", image=s.image_id)
        K = np.array(K[0]).reshape(3, 3).T  # rerun stores it column-major
        assert np.allclose(K[:, :2], s.camera.K[:, :2]) and np.allclose(K[:2, 2], s.camera.K[:2, 2] + 0.5)
        intr = s.camera.intrinsics
        assert component(viewed[IMAGE], "Pinhole:resolution", image=s.image_id) == [[[intr.width, intr.height]]]
        (t_cam,) = component(viewed[CAMERA], "Transform3D:translation", image=s.image_id)
        assert np.allclose(t_cam[0], s.camera.T_world_cam[:3, 3], atol=1e-6)
        for g in s.gts:
            rows = viewed[f"{TRUTH}/{g.instance_id}_{g.label}"]
            (R,) = component(rows, "Transform3D:mat3x3", image=s.image_id)
            (t,) = component(rows, "Transform3D:translation", image=s.image_id)
            assert np.allclose(np.array(R[0]).reshape(3, 3).T, g.T_cam_obj[:3, :3], atol=1e-6)
            assert np.allclose(t[0], g.T_cam_obj[:3, 3], atol=1e-6)
            mesh = component(rows, "Mesh3D:vertex_positions")
            assert mesh and np.allclose(mesh[0], load_catalog().get(g.label).vertices, atol=1e-6)


def test_the_world_is_z_up_and_the_camera_frame_is_opencv_rdf(viewed):
    view = pytest.importorskip("rerun").components.ViewCoordinates
    right, forward, up, down = 3, 5, 1, 2  # rerun's ViewDir codes
    assert view.RIGHT_HAND_Z_UP.as_arrow_array().to_pylist() == [[right, forward, up]]
    assert view.RDF.as_arrow_array().to_pylist() == [[right, down, forward]]  # OpenCV: x right, y down, z ahead
    assert component(viewed["world"], "ViewCoordinates:xyz") == [[[right, forward, up]]]
    assert {tuple(x[0]) for x in component(viewed[IMAGE], "Pinhole:camera_xyz")} == {(right, down, forward)}
    ((context,),) = component(viewed["world"], "AnnotationContext:context")
    infos = {c["class_id"]: c["class_description"]["info"] for c in context}
    assert infos[0]["label"] == "background"
    colours = palette(max(c.category_id for c in load_catalog()) + 1)
    for c in load_catalog():  # the segmentation's classes: name and colour (RGBA packed in a uint32)
        r, g, b = (int(x) for x in colours[c.category_id])
        assert infos[c.category_id]["label"] == c.name and infos[c.category_id]["color"] == (r << 24) | (g << 16) | (
            b << 8) | 255


def test_evaluate_rrd_holds_each_stages_estimates_and_the_reports_errors(dataset, tmp_path):
    out, rrd = tmp_path / "report", tmp_path / "eval.rrd"
    assert main(["evaluate", "--data", str(dataset), "--split", "val", "--pose", "mask,mesh", "--out", str(out),
                 "--quiet", "--rrd", str(rrd)]) == 0
    rec = read_rrd(rrd)
    rows = [r for r in csv.DictReader(open(out / "instances.csv")) if r["stage"] == "mesh_pose"]
    assert [r for r in rows if r["adds_m"]]
    for r in rows:
        logged = component(rec.get(f"{ERRORS}/mesh_pose/{r['instance_id']}_{r['label']}", []), "Scalars:scalars")
        assert logged == ([[pytest.approx(float(r["adds_m"]))]] if r["adds_m"] else [])  # none: no pose
    mask_rows = [r for r in csv.DictReader(open(out / "instances.csv")) if r["stage"] == "mask_pose"]
    r = mask_rows[0]
    assert component(rec[f"{ERRORS}/mask_pose/{r['instance_id']}_{r['label']}"], "Scalars:scalars") == \
        [[pytest.approx(float(r["t_err_m"]))]]
    poses = list(csv.DictReader(open(out / "meshpose_tablesim-val.csv")))
    boxes = {p: v for p, v in rec.items() if p.startswith("world/camera/estimates/mesh_pose/")}
    assert len(boxes) == len(poses)
    for p, (_, rows_) in zip(poses, sorted(boxes.items())):
        (t,) = component(rows_, "Transform3D:translation")
        assert np.allclose(np.array(t[0]) * 1000, [float(x) for x in p["t"].split()], atol=1e-3)
        assert component(rows_, "Boxes3D:half_sizes")
    points = [p for p in rec if p.startswith("world/camera/estimates/mask_pose/")]
    assert points and all(component(rec[p], "Points3D:positions") for p in points)  # position only: no box


def _sample(image_id: int, labels: list[str]) -> Sample:
    catalog = load_catalog()
    intr = CameraIntrinsics.centred(8, 6, 6.0)
    camera = Camera(intr, make_pose(rot_z(0.3), [0.1, 0.2, 1.5]))
    mask = np.zeros((6, 8), bool)
    gts = []
    for k, label in enumerate(labels, 1):
        m = mask.copy()
        m[k, k] = True
        cls = catalog.get(label)
        gts.append(Truth(k, label, cls.category_id, make_pose(t=[0.01 * k, 0.0, 1.0]), m, 1.0, None, 40.0 * k))
    depth = np.full((6, 8), 1.0, np.float32)
    return Sample("val", 0, image_id, image_id, np.zeros((6, 8, 3), np.uint8), depth, camera, tuple(gts))


def test_an_object_a_later_image_lacks_is_cleared_there(tmp_path):
    rrd = tmp_path / "clear.rrd"
    log = RerunLog(open_stream("test", rrd), load_catalog())
    for image_id, labels in ((1, ["cup", "bowl"]), (2, ["cup"]), (3, ["cup", "bowl"]), (4, [])):
        log.set_time("image", image_id)
        log.sample(_sample(image_id, labels))
    log.close()
    rec = read_rrd(rrd)
    bowl = rec[f"{TRUTH}/2_bowl"]
    assert [r["image"] for r in bowl if "Clear:is_recursive" in r] == [2, 4]
    assert [r["image"] for r in bowl if r.get("Mesh3D:vertex_positions")] == [1, 3]  # sent again after the clear
    assert [r["image"] for r in rec[f"{TRUTH}/1_cup"] if r.get("Mesh3D:vertex_positions")] == [1]  # once
    (seg,) = component(rec[f"{IMAGE}/segmentation"], "SegmentationImage:buffer", image=4)
    assert not any(bytes(seg[0]))  # an image without objects: all background, not the last image's classes


def test_compressed_depth_is_16_bit_millimetres(tmp_path):
    cv2 = pytest.importorskip("cv2")
    rrd = tmp_path / "png.rrd"
    log = RerunLog(open_stream("test", rrd), load_catalog(), compress=True)
    log.set_time("image", 1)
    sample = _sample(1, ["cup"])
    log.sample(sample)
    log.close()
    rows = read_rrd(rrd)[f"{IMAGE}/depth"]
    (blob,) = component(rows, "EncodedDepthImage:blob")
    depth = cv2.imdecode(np.frombuffer(bytes(blob[0]), np.uint8), cv2.IMREAD_UNCHANGED)
    assert depth.dtype == np.uint16 and np.array_equal(depth, np.rint(sample.depth * 1000))
    assert component(rows, "EncodedDepthImage:meter") == [[1000.0]]


def test_track_steps_give_a_time_line_with_trails_and_per_object_errors(tmp_path, renderer, thesis_scene):
    rrd = tmp_path / "track.rrd"
    log = RerunLog(open_stream("test", rrd), load_catalog())
    frame = renderer.render(thesis_scene)
    obj = next(o for o in frame.objects if o.px_count_visib > 0)
    shifts = (0.0, 0.01, 0.02)
    for k, dx in enumerate(shifts):
        T = obj.T_cam_obj.copy()
        T[0, 3] += dx
        est = Estimate(7, obj.label, obj.category_id, T, frame.camera.T_world_cam @ T, 0.9,
                       "lost" if k == 2 else "tracking")
        errors = log_track_step(log, 0.1 * k, frame, {"particle": [est]})
        err = errors["particle"][(obj.instance_id, obj.label)]
        if k == 2:
            assert np.isnan(err)  # a lost track has no error
        else:  # ADD-S of a shift: 0 for none, at most the shift (the nearest model point may be nearer)
            assert 0 < err <= dx + 1e-9 if dx else err == pytest.approx(0.0, abs=1e-9)
    log.close()
    rec = read_rrd(rrd)
    name = f"7_{obj.label}"
    assert len(component(rec[f"{TRACKS}/particle/{name}"], "Boxes3D:half_sizes")) == 3
    trails = component(rec[f"{TRAILS}/particle/{name}"], "LineStrips3D:strips")
    assert [len(s[0]) for s in trails] == [1, 2, 3]  # the trail grows by one position a frame
    assert np.allclose(np.array(trails[-1][0])[:, 0] - obj.T_cam_obj[0, 3], shifts, atol=1e-6)
    errs = rec[f"{ERRORS}/particle/{obj.instance_id}_{obj.label}"]
    times = [r["time"].total_seconds() for r in errs if r.get("Scalars:scalars")]
    assert times == pytest.approx([0.0, 0.1])  # seconds; none while lost
    assert set(component(rec[f"{TRACKS}/particle/{name}"], "Boxes3D:labels")[-1][0].split()) >= {"lost"}


def test_env_demo_logs_every_step(tmp_path):
    rrd = tmp_path / "env.rrd"
    assert main(["env-demo", "--policy", "random", "--width", "64", "--height", "48", "--max-steps", "3",
                 "--out", str(tmp_path / "demo.gif"), "--rrd", str(rrd)]) == 0
    rec = read_rrd(rrd)
    assert sorted(r["step"] for r in rec[f"{IMAGE}/rgb"]) == [0, 1, 2, 3]
    assert [len(p) for p in component(rec["world/grips"], "Points3D:positions")] == [2] * 4
    assert len(component(rec["reward"], "Scalars:scalars")) == 4


def test_bad_rrd_paths_and_a_missing_sdk_say_what_to_do(tmp_path, monkeypatch):
    with pytest.raises(ConfigError, match=r"ending in \.rrd, found 'x\.txt'"):
        open_stream("test", tmp_path / "x.txt")
    with pytest.raises(ConfigError, match="expected an .rrd file to write or spawn=True"):
        open_stream("test")
    (tmp_path / "file").write_text("")
    with pytest.raises(ConfigError, match="to be a file tablesim can write"):
        open_stream("test", tmp_path / "file" / "x.rrd")
    for var in ("DISPLAY", "WAYLAND_DISPLAY"):
        monkeypatch.delenv(var, raising=False)
    if sys.platform.startswith("linux"):
        with pytest.raises(ConfigError, match="expected a display .* --rrd FILE.rrd"):
            open_stream("test", spawn=True)
    monkeypatch.setitem(sys.modules, "rerun", None)
    with pytest.raises(ConfigError, match=r"pip install 'tablesim\[viewer\]'"):
        open_stream("test", tmp_path / "y.rrd")


def test_log_estimates_pairs_each_truth_with_the_nearest_estimate_of_its_class(tmp_path):
    rrd = tmp_path / "est.rrd"
    sample = _sample(1, ["cup", "cup", "bowl"])
    log = log_sample(open_stream("test", rrd), sample, load_catalog())
    cup1, cup2, _ = sample.gts
    far, near = cup2.T_cam_obj.copy(), cup1.T_cam_obj.copy()
    far[2, 3] += 0.03
    near[2, 3] += 0.01
    estimates = [PoseEstimate("cup", cup1.category_id, far, 0.8, 0, has_rotation=False),
                 PoseEstimate("cup", cup1.category_id, near, 0.9, 1, has_rotation=False)]
    errors = log_estimates(log, "mask_pose", estimates, sample.gts)
    log.close()
    assert errors[(1, "cup")] == pytest.approx(0.01) and errors[(2, "cup")] == pytest.approx(
        np.linalg.norm(far[:3, 3] - cup2.T_cam_obj[:3, 3]))
    assert np.isnan(errors[(3, "bowl")])  # no bowl estimate
    rec = read_rrd(rrd)
    assert component(rec[f"{ERRORS}/mask_pose/1_cup"], "Scalars:scalars") == [[pytest.approx(0.01)]]
    assert f"{ERRORS}/mask_pose/3_bowl" not in rec
    assert sorted(p for p in rec if p.startswith("world/camera/estimates/")) == [
        "world/camera/estimates/mask_pose/0_cup", "world/camera/estimates/mask_pose/1_cup"]


def test_track_demo_logs_one_frame_per_gif_frame(tmp_path, capsys):
    rrd = tmp_path / "track.rrd"
    assert main(["track-demo", "--out", str(tmp_path / "t.gif"), "--tracker", "particle", "--seconds", "0.2",
                 "--width", "160", "--height", "120", "--rrd", str(rrd)]) == 0
    frames = int(capsys.readouterr().out.split("(")[1].split()[0])
    rec = read_rrd(rrd)
    times = sorted(r["time"].total_seconds() for r in rec[f"{IMAGE}/rgb"])
    assert len(times) == frames == 3 and times == pytest.approx([0.0, 0.1, 0.2])
    tracks = [p for p in rec if p.startswith(f"{TRACKS}/particle/")]
    assert tracks and all(p.replace(TRACKS, TRAILS) in rec for p in tracks)


def test_stage_names_become_plain_entity_path_parts():
    rr = pytest.importorskip("rerun")
    for stage, part in (("particle@1s", "particle_at_1s"), ("mesh_pose+0.020", "mesh_pose_plus0.020"),
                        ("mesh_pose-0.010", "mesh_pose-0.010"), ("mask_pose", "mask_pose")):
        assert entity_part(stage) == part and rr.escape_entity_path_part(part) == part  # nothing left to escape
