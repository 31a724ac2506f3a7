"""``evaluate --poses``: another method's BOP 19 results scored as the BOP toolkit does (targets, inst_count,
valid ground truth, n_top, greedy matching), on a tablesim dataset and on a hand-built BOP dataset of the other
conventions (tests/test_bop_input.py). Results are made from the ground truth, so every score is known."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tablesim.catalog import load_catalog
from tablesim.dataset import bop
from tablesim.errors import ConfigError, DatasetError
from tablesim.eval.bop_results import evaluate_poses, read_results, result_name, valid_targets
from tablesim.frame import Truth
from test_bop_input import build_bop

from conftest import small_dataset

HEADER = "scene_id,im_id,obj_id,score,R,t,time"


@pytest.fixture(scope="module")
def datasets(tmp_path_factory):
    ds = small_dataset(tmp_path_factory, "bopres", num=4, split="train=0.5,val=0.5")
    return ds, build_bop(ds, tmp_path_factory.mktemp("bopres_root") / "mybop")


def _truth_rows(root, split: str):
    """(scene_id, im_id, obj_id, R (3, 3), t mm) of every ground truth as its files state it."""
    rows = []
    for scene in sorted((root / split).iterdir()):
        gts = bop.load_json(scene / "scene_gt.json", keys_to_int=True)
        for im_id in sorted(gts):
            for gt in gts[im_id]:
                rows.append((int(scene.name), im_id, gt["obj_id"], np.asarray(gt["cam_R_m2c"]).reshape(3, 3),
                             np.asarray(gt["cam_t_m2c"], dtype=np.float64)))
    return rows


def _write(path, rows, score=1.0, time=0.25):
    lines = [HEADER] + [f"{s},{i},{o},{score},{' '.join(map(str, R.ravel()))},{' '.join(map(str, t))},{time}"
                        for s, i, o, R, t in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


def _diameters_mm(root):
    info = json.loads((root / "models_eval" / "models_info.json").read_text())
    return {int(k): v["diameter"] for k, v in info.items()}


def test_ground_truth_as_results_scores_one(datasets, tmp_path):
    ds, root = datasets
    ours = evaluate_poses(_write(tmp_path / "truth_tablesim-val.csv", _truth_rows(ds / "bop", "val")),
                          tmp_path / "a", data=ds)["bop_results"]
    theirs = evaluate_poses(_write(tmp_path / "truth_mybop-test.csv", _truth_rows(root, "test")),
                            tmp_path / "b", bop=root)["bop_results"]
    for sc in (ours, theirs):
        assert (sc["ar_vsd"], sc["ar_mssd"], sc["ar_mspd"], sc["ar"]) == (1.0, 1.0, 1.0, 1.0)
        assert sc["average_time_per_image"] == pytest.approx(0.25)
        assert sc["estimates_left_out"] == sc["estimates"] - sc["targets"]  # only instances below 10 % visible
    assert ours["targets"] == theirs["targets"] > 0
    assert set(ours["per_object"]) <= set(load_catalog().names)  # a tablesim dataset: its class names
    assert all(name.startswith("obj_") for name in theirs["per_object"])
    md = (tmp_path / "b" / "report.md").read_text()
    assert md.startswith("# BOP 19 scores of truth on mybop (test)") and "| all |" in md


def test_known_translation_error_gives_the_known_mssd_recall(datasets, tmp_path):
    """A pure translation d gives MSSD = |d| under any symmetry; at d = 0.22 diameter an estimate is correct
    at the 6 thresholds 0.25..0.5 of 0.05..0.5: AR_MSSD = 0.6 exactly."""
    _, root = datasets
    diam = _diameters_mm(root)
    rows = [(s, i, o, R, t + np.array([0.22 * diam[o], 0.0, 0.0])) for s, i, o, R, t in _truth_rows(root, "test")]
    sc = evaluate_poses(_write(tmp_path / "moved_mybop-test.csv", rows), tmp_path / "o", bop=root,
                        with_vsd=False)["bop_results"]
    assert sc["ar_mssd"] == pytest.approx(0.6, abs=1e-12)
    assert sc["ar_vsd"] is None and sc["ar"] == pytest.approx((sc["ar_mssd"] + sc["ar_mspd"]) / 2)
    assert sc["ar_mspd"] < 1.0


def test_only_the_best_scored_inst_count_estimates_count(datasets, tmp_path):
    _, root = datasets
    truth = _truth_rows(root, "test")
    far = [(s, i, o, R, t + np.array([0.0, 0.0, 500.0])) for s, i, o, R, t in truth]
    lines = [HEADER]
    for (s, i, o, R, t), (_, _, _, _, t_far) in zip(truth, far):
        lines.append(f"{s},{i},{o},0.9,{' '.join(map(str, R.ravel()))},{' '.join(map(str, t))},0.1")
        lines.append(f"{s},{i},{o},0.5,{' '.join(map(str, R.ravel()))},{' '.join(map(str, t_far))},0.1")
    good_first = tmp_path / "a_mybop-test.csv"
    good_first.write_text("\n".join(lines) + "\n")
    sc = evaluate_poses(good_first, tmp_path / "a", bop=root, with_vsd=False)["bop_results"]
    assert sc["ar"] == 1.0 and sc["estimates_left_out"] >= sc["estimates"] // 2
    swapped = tmp_path / "b_mybop-test.csv"  # the far estimates now score higher: they take the n_top places
    swapped.write_text(good_first.read_text().replace(",0.9,", ",0.1,"))
    assert evaluate_poses(swapped, tmp_path / "b", bop=root, with_vsd=False)["bop_results"]["ar_mssd"] == 0.0


def test_sphere_rotation_is_free(datasets, tmp_path):
    ds, _ = datasets
    rows = _truth_rows(ds / "bop", "val")
    sphere = [(s, i, o, R, t) for s, i, o, R, t in rows if o == 2]
    if not sphere:
        pytest.skip("no sphere in this small dataset")
    turn = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    rows = [(s, i, o, turn @ R if o == 2 else R, t) for s, i, o, R, t in rows]
    sc = evaluate_poses(_write(tmp_path / "turned_tablesim-val.csv", rows), tmp_path / "o", data=ds,
                        with_vsd=False)["bop_results"]
    assert sc["ar"] == 1.0 and sc["rotation_ignored"] == len(sphere)


def test_bop24_image_targets_give_the_same_targets(datasets, tmp_path):
    import shutil

    _, root = datasets
    copy = tmp_path / "mybop"
    shutil.copytree(root, copy)
    targets = json.loads((copy / "test_targets_bop19.json").read_text())
    (copy / "test_targets_bop19.json").unlink()
    images = sorted({(t["scene_id"], t["im_id"]) for t in targets})
    (copy / "test_targets_bop24.json").write_text(json.dumps([{"scene_id": s, "im_id": i} for s, i in images]))
    rows = _truth_rows(copy, "test")
    a = evaluate_poses(_write(tmp_path / "t_mybop-test.csv", rows), tmp_path / "a", bop=root, with_vsd=False)
    b = evaluate_poses(_write(tmp_path / "t_mybop-test.csv", rows), tmp_path / "b", bop=copy, with_vsd=False)
    # build_bop's inst_count counts every instance; BOP 24 image targets count those >= 10 % visible
    assert b["bop_results"]["ar"] == 1.0 and 0 < b["bop_results"]["targets"] <= a["bop_results"]["targets"]


def test_valid_targets_are_the_most_visible():
    def truth(i, obj, visib):
        return Truth(instance_id=i, label="x", category_id=obj, T_cam_obj=np.eye(4),
                     mask_visib=np.zeros((2, 2), bool), visib_fract=visib)

    gts = [truth(1, 3, 0.2), truth(2, 3, 0.9), truth(3, 4, 0.5), truth(4, 3, 0.9)]
    valid = valid_targets(gts, {3: 2})
    assert [g.instance_id for g in valid[3]] == [2, 4] and set(valid) == {3}


def test_bad_results_are_refused(datasets, tmp_path):
    _, root = datasets
    truth = _truth_rows(root, "test")
    with pytest.raises(DatasetError, match="METHOD_DATASET-SPLIT"):
        result_name(tmp_path / "my_method_mybop-test.csv")
    assert result_name("x/pose_tless-test-primesense.csv") == ("pose", "tless", "test-primesense")
    assert result_name("m_ycbv-test_run3.csv") == ("m", "ycbv", "test")
    good = _write(tmp_path / "m_mybop-test.csv", truth)
    row = good.read_text().split("\n")[1]
    s, i, o, _, R, t, _ = row.split(",")
    cases = {
        "7 comma-separated": f"{s},{i},{o},1.0,{R},{t}",
        "rotation matrix": f"{s},{i},{o},1.0,2 0 0 0 1 0 0 0 1,{t},0.25",
        "9 space-separated": f"{s},{i},{o},1.0,1 0 0 0 1 0 0 0 x,{t},0.25",
        "3 finite": f"{s},{i},{o},1.0,{R},1 2,0.25",
        "one time": f"{row}\n{s},{i},{o},0.5,{R},{t},0.75",
        "a finite score": f"{s},{i},{o},nan,{R},{t},0.25",
        "integer scene_id": f"{s}.5,{i},{o},1.0,{R},{t},0.25",
    }
    for message, edit in cases.items():  # one bad line each
        bad = tmp_path / "bad_mybop-test.csv"
        bad.write_text(f"{HEADER}\n{edit}\n")
        with pytest.raises(DatasetError, match=message):
            read_results(bad)
    bad.write_text(HEADER + "\n")
    with pytest.raises(DatasetError, match="at least one estimate"):
        read_results(bad)
    with pytest.raises(DatasetError, match="found none"):
        read_results(tmp_path / "absent_mybop-test.csv")
    unknown = _write(tmp_path / "u_mybop-test.csv", [(0, truth[0][1], 99, truth[0][3], truth[0][4])])
    with pytest.raises(DatasetError, match=r"obj_ids \[99\]"):
        evaluate_poses(unknown, tmp_path / "o", bop=root, with_vsd=False)
    with pytest.raises(ConfigError, match="--split test"):
        evaluate_poses(good, tmp_path / "o", bop=root, split="val")
    with pytest.raises(ConfigError, match="exactly one"):
        evaluate_poses(good, tmp_path / "o")
    # the checks run before any scoring: nothing is written
    assert not (tmp_path / "o" / "report.json").exists()


def test_cli_evaluate_poses(datasets, tmp_path, capsys):
    from tablesim.cli import main

    _, root = datasets
    csv = _write(tmp_path / "truth_mybop-test.csv", _truth_rows(root, "test"))
    assert main(["evaluate", "--bop", str(root), "--poses", str(csv), "--no-vsd", "--quiet",
                 "--out", str(tmp_path / "o")]) == 0
    out = capsys.readouterr().out
    assert out.startswith("AR 1.000 (VSD -, MSSD 1.000, MSPD 1.000)") and "report.md" in out
    assert json.loads((tmp_path / "o" / "report.json").read_text())["config"]["method"] == "truth"
    bad = tmp_path / "bad.csv"
    bad.write_text(csv.read_text())
    assert main(["evaluate", "--bop", str(root), "--poses", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "METHOD_DATASET-SPLIT" in capsys.readouterr().err


def test_own_results_file_scores_as_the_report(datasets, tmp_path):
    """``evaluate``'s BOP scores (each target scored with its mask-matched estimate, sampled model points) and
    ``--poses`` on the results file it wrote (the toolkit's matching, mesh vertices) agree."""
    from tablesim.eval.harness import EvalConfig, evaluate

    ds, _ = datasets
    report = evaluate(EvalConfig(data=str(ds), split="val", pose=("mesh",)), tmp_path / "r", show_progress=False)
    own = report["pose"]["mesh_pose"]["all"]
    sc = evaluate_poses(tmp_path / "r" / "meshpose_tablesim-val.csv", tmp_path / "p", data=ds)["bop_results"]
    assert sc["targets"] == own["n"]
    for key in ("ar_vsd", "ar_mssd", "ar_mspd", "ar"):
        assert sc[key] == pytest.approx(own[key], abs=0.03), key
