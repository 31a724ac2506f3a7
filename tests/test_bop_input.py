"""``evaluate --bop``: a standard BOP dataset built by hand in the other conventions (depth_scale 0.1, per-image K
from a crop, model origins off the bounding-box centre, image ids that skip, a .jpg image, a targets file), from a
tiny tablesim dataset; its scores with ground-truth masks match those on the original."""

from __future__ import annotations

import json
import shutil

import cv2
import numpy as np
import pytest

from tablesim.codecs import depth_to_png, read_depth_png
from tablesim.dataset import bop
from tablesim.dataset.bop_input import BopDatasetReader
from tablesim.errors import ConfigError, DatasetError
from tablesim.eval.harness import EvalConfig, evaluate
from tablesim.io import read_png, write_png

from conftest import small_dataset

SHIFT_MM = np.array([7.0, -5.0, 3.0])  # new model origin = old origin - SHIFT (vertices move by +SHIFT)
CROP = (4, 2)  # px cut off the left and top of odd images


def _im_id(k: int) -> int:
    return 3 * k + 5  # ids that skip


def _shift_symmetries(record: dict) -> dict:
    record = dict(record)
    c = SHIFT_MM
    disc = []
    for flat in record.get("symmetries_discrete", []):
        S = np.asarray(flat, dtype=np.float64).reshape(4, 4)
        S[:3, 3] = S[:3, 3] + c - S[:3, :3] @ c
        disc.append(S.ravel().tolist())
    if disc:
        record["symmetries_discrete"] = disc
    record["symmetries_continuous"] = [{"axis": s["axis"], "offset": (np.asarray(s["offset"]) + c).tolist()}
                                       for s in record.get("symmetries_continuous", [])]
    for axis, key in enumerate(("min_x", "min_y", "min_z")):
        record[key] = record[key] + c[axis]
    return record


def build_bop(ds, root, split: str = "val"):
    """Rewrite ``ds``'s BOP part of ``split`` into a standard BOP dataset ``root`` (split ``test``)."""
    src = ds / "bop"
    (root / "models_eval").mkdir(parents=True)
    info = json.loads((src / "models_eval" / "models_info.json").read_text())
    for key in info:
        ply = bop.load_ply(src / "models_eval" / f"obj_{int(key):06d}.ply")
        (root / "models_eval" / f"obj_{int(key):06d}.ply").write_bytes(
            bop.ply_bytes(ply["pts"] + SHIFT_MM, ply["normals"], ply["faces"]))
    (root / "models_eval" / "models_info.json").write_text(json.dumps({k: _shift_symmetries(v)
                                                                        for k, v in info.items()}))
    targets = []
    for scene in sorted((src / split).iterdir()):
        out = root / "test" / scene.name
        for sub in ("rgb", "depth", "mask", "mask_visib"):
            (out / sub).mkdir(parents=True)
        cams = bop.load_json(scene / "scene_camera.json", keys_to_int=True)
        gts = bop.load_json(scene / "scene_gt.json", keys_to_int=True)
        infos = bop.load_json(scene / "scene_gt_info.json", keys_to_int=True)
        new_cams, new_gts, new_infos = {}, {}, {}
        for k, im in enumerate(sorted(cams)):
            new = _im_id(k)
            cam = dict(cams[im])
            x0, y0 = CROP if k % 2 else (0, 0)
            K = np.asarray(cam["cam_K"], dtype=np.float64).reshape(3, 3)
            K[0, 2] -= x0
            K[1, 2] -= y0
            cam["cam_K"] = K.ravel().tolist()
            depth = read_depth_png(scene / "depth" / f"{im:06d}.png", cam["depth_scale"])
            cam["depth_scale"] = 0.1
            write_png(out / "depth" / f"{new:06d}.png", depth_to_png(depth[y0:, x0:], 0.1))
            rgb = read_png(scene / "rgb" / f"{im:06d}.png", "rgb")[y0:, x0:]
            if k % 2:
                cv2.imwrite(str(out / "rgb" / f"{new:06d}.jpg"), rgb[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 95])
            else:
                write_png(out / "rgb" / f"{new:06d}.png", rgb)
            new_cams[str(new)] = cam
            new_gts[str(new)], new_infos[str(new)] = [], infos[im]
            for g, gt in enumerate(gts[im]):
                R = np.asarray(gt.pop(bop.TRUE_ROTATION_KEY, gt["cam_R_m2c"]), dtype=np.float64).reshape(3, 3)
                t = np.asarray(gt["cam_t_m2c"], dtype=np.float64) - R @ SHIFT_MM
                new_gts[str(new)].append({"obj_id": gt["obj_id"], "cam_R_m2c": R.ravel().tolist(),
                                          "cam_t_m2c": t.tolist()})
                for sub in ("mask", "mask_visib"):
                    m = read_png(scene / sub / f"{im:06d}_{g:06d}.png", "gray")[y0:, x0:]
                    write_png(out / sub / f"{new:06d}_{g:06d}.png", m)
            for obj_id in sorted({gt["obj_id"] for gt in gts[im]}):
                n = sum(gt["obj_id"] == obj_id for gt in gts[im])
                targets.append({"im_id": new, "inst_count": n, "obj_id": obj_id, "scene_id": int(scene.name)})
        for name, content in (("scene_camera", new_cams), ("scene_gt", new_gts), ("scene_gt_info", new_infos)):
            (out / f"{name}.json").write_text(json.dumps(content))
    (root / "test_targets_bop19.json").write_text(json.dumps(targets))
    return root


@pytest.fixture(scope="module")
def datasets(tmp_path_factory):
    ds = small_dataset(tmp_path_factory, "bopin", num=4, split="train=0.5,val=0.5")
    return ds, build_bop(ds, tmp_path_factory.mktemp("boproot") / "mybop")


def test_reader_converts_units_frames_and_ids(datasets):
    from tablesim.dataset.reader import DatasetReader

    ds, root = datasets
    ours = DatasetReader(ds).split("val")
    theirs = BopDatasetReader(root).split("test")
    assert len(theirs) == len(ours) == 2
    assert [im for _, im in theirs.keys] == [_im_id(0), _im_id(1)]
    for k in range(2):
        a, b = ours[k], theirs[k]
        x0, y0 = CROP if k % 2 else (0, 0)
        np.testing.assert_allclose(b.depth, a.depth[y0:, x0:], atol=1e-4)
        np.testing.assert_allclose(b.camera.K[:2, 2], a.camera.K[:2, 2] - [x0, y0])
        assert len(b.gts) == len(a.gts)
        cat_a, cat_b = ours.reader.catalog, theirs.reader.catalog
        for ga, gb in zip(a.gts, b.gts):
            assert gb.label == f"obj_{ga.category_id:06d}" and gb.category_id == ga.category_id
            np.testing.assert_array_equal(gb.mask_visib, ga.mask_visib[y0:, x0:])
            # the same model point lands at the same camera point in both frames
            p_old = cat_a.by_id(ga.category_id).vertices[:5]
            p_new = p_old + SHIFT_MM * 1e-3
            cam_a = p_old @ ga.T_cam_obj[:3, :3].T + ga.T_cam_obj[:3, 3]
            cam_b = p_new @ gb.T_cam_obj[:3, :3].T + gb.T_cam_obj[:3, 3]
            np.testing.assert_allclose(cam_b, cam_a, atol=1e-6)
            cls_a, cls_b = cat_a.by_id(ga.category_id), cat_b.by_id(ga.category_id)
            assert cls_b.diameter == pytest.approx(cls_a.diameter, abs=1e-6)
            assert len(cls_b.symmetries_discrete) == len(cls_a.symmetries_discrete)
            for (ax_a, off_a), (ax_b, off_b) in zip(cls_a.symmetries_continuous, cls_b.symmetries_continuous):
                np.testing.assert_allclose(ax_b, ax_a, atol=1e-9)
                np.testing.assert_allclose(off_b, off_a + SHIFT_MM * 1e-3, atol=1e-9)


def test_evaluate_bop_scores_as_the_original(datasets, tmp_path):
    ds, root = datasets
    pose = ("mask", "mesh")
    a = evaluate(EvalConfig(data=str(ds), split="val", pose=pose), tmp_path / "a", show_progress=False)
    b = evaluate(EvalConfig(bop=str(root), split="test", pose=pose), tmp_path / "b", show_progress=False)
    assert b["images"] == a["images"] == 2
    sa, sb = a["segmentation"], b["segmentation"]
    assert sb["n_gt"] == sa["n_gt"] and sb["detection_rate"] == sa["detection_rate"] == 100.0
    assert sb["mask_ap"]["mAP"] == pytest.approx(sa["mask_ap"]["mAP"], abs=1e-6)
    for stage in ("mask_pose", "mesh_pose"):
        ma, mb = a["pose"][stage]["mean"], b["pose"][stage]["mean"]
        assert mb["t_auc"] == pytest.approx(ma["t_auc"], abs=2.0), stage
    ma, mb = a["pose"]["mesh_pose"]["mean"], b["pose"]["mesh_pose"]["mean"]
    assert mb["adds_auc"] == pytest.approx(ma["adds_auc"], abs=2.0)
    # 2 images: measured gaps 0.078 (0.894 / 0.816) before the mesh pose's search cuts of issue 22 item 8 and 0.109
    # (0.903 / 0.794) after them; the BOP path starts from the generic rotations only (see below)
    assert mb["ar_vsd"] == pytest.approx(ma["ar_vsd"], abs=0.15)
    # no stable poses for BOP models: the mesh pose starts from generic rotations (bop_input's docstring)
    assert mb["ar"] == pytest.approx(ma["ar"], abs=0.2)
    assert (tmp_path / "b" / "report.md").read_text().startswith(f"# Evaluation: `{root}` (BOP)")
    assert (tmp_path / "b" / "meshpose_mybop-test.csv").is_file()


def test_bad_bop_input_is_refused(datasets, tmp_path):
    _, root = datasets
    with pytest.raises(ConfigError, match="tracking"):
        EvalConfig(bop=str(root), split="test", tracker="particle")
    for segmenter in ("color", "learned"):
        with pytest.raises(ConfigError, match="tablesim's object classes"):
            EvalConfig(bop=str(root), split="test", segmenter=segmenter)
    with pytest.raises(ConfigError, match="exactly one"):
        EvalConfig(data=str(root), bop=str(root))
    broken = tmp_path / "nomodels"
    shutil.copytree(root, broken)
    (broken / "models_eval" / "models_info.json").unlink()
    with pytest.raises(DatasetError, match="models_info.json"):
        evaluate(EvalConfig(bop=str(broken), split="test"), tmp_path / "o1", show_progress=False)
    missing = tmp_path / "noimage"
    shutil.copytree(root, missing)
    targets = json.loads((missing / "test_targets_bop19.json").read_text())
    targets.append({**targets[0], "im_id": 999})
    (missing / "test_targets_bop19.json").write_text(json.dumps(targets))
    with pytest.raises(DatasetError, match="image 999"):
        evaluate(EvalConfig(bop=str(missing), split="test"), tmp_path / "o2", show_progress=False)
    targets[-1] = {**targets[0], "obj_id": 99}
    (missing / "test_targets_bop19.json").write_text(json.dumps(targets))
    with pytest.raises(DatasetError, match=r"obj_ids \[99\]"):
        evaluate(EvalConfig(bop=str(missing), split="test"), tmp_path / "o3", show_progress=False)


def test_cli_evaluate_bop(datasets, tmp_path, capsys):
    from tablesim.cli import main

    _, root = datasets
    assert main(["evaluate", "--bop", str(root), "--split", "test", "--pose", "mask", "--quiet",
                 "--out", str(tmp_path)]) == 0
    assert "maskpose_mybop-test.csv" in capsys.readouterr().out
    assert json.loads((tmp_path / "report.json").read_text())["config"]["bop"] == str(root)
    assert main(["evaluate", "--bop", str(root), "--split", "test", "--tracker", "particle",
                 "--out", str(tmp_path)]) == 2
    assert "tracking replays" in capsys.readouterr().err


def test_split_type_folder_reads_the_test_targets(datasets, tmp_path):
    _, root = datasets
    typed = tmp_path / "tless"
    shutil.copytree(root, typed)
    (typed / "test").rename(typed / "test_primesense")
    split = BopDatasetReader(typed).split("test_primesense")
    assert len(split) == 2 and split[1].im_id == _im_id(1)
    with pytest.raises(DatasetError, match="split folder 'val'"):
        BopDatasetReader(typed).split("val")
    (typed / "models_eval").rename(typed / "models")  # no models_eval: models/ is read
    assert BopDatasetReader(typed).catalog.names[0] == "obj_000001"
