import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tablesim.dataset.generate import GenerateConfig, format_summary, generate
from tablesim.errors import ConfigError
from tablesim.versions import stack

from conftest import SMALL_CAMERA

CFG = GenerateConfig(num=8, preset="clutter", seed=3, shard_size=3, split="train=0.75,val=0.25",
                     camera=dict(SMALL_CAMERA))


def tree_hashes(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


@pytest.fixture(scope="module")
def one_worker(tmp_path_factory):
    out = tmp_path_factory.mktemp("gen1")
    result = generate(out, CFG, workers=1, show_progress=False)
    return out, result


def test_manifest_and_layout(one_worker):
    out, result = one_worker
    manifest = json.loads((out / "dataset.json").read_text())
    assert manifest["config"] == CFG.as_dict() and manifest["seed"] == 3
    assert manifest["counts"]["per_split"] == {"train": 6, "val": 2}
    assert manifest["files"]["coco"] == {"train": "coco/train.json", "val": "coco/val.json"}
    assert manifest["files"]["bop_root"] == "bop"
    assert (out / "preview.png").stat().st_size > 1000
    assert sum(manifest["counts"]["instances_per_class"].values()) == 8 * 7  # clutter: exactly 7 objects
    assert not list(out.rglob("*.tmp")), "no temporary files may remain"
    assert len(list((out / "bop" / "train" / "000000" / "rgb").glob("*.png"))) == 6


def test_two_workers_give_the_same_bytes(one_worker, tmp_path):
    out, _ = one_worker
    generate(tmp_path / "gen2", CFG, workers=2, show_progress=False)
    assert tree_hashes(tmp_path / "gen2") == tree_hashes(out)


def test_ray_backend_gives_the_same_bytes(one_worker, tmp_path):
    pytest.importorskip("ray")
    out, _ = one_worker
    generate(tmp_path / "ray", CFG, workers=2, backend="ray", show_progress=False)
    assert tree_hashes(tmp_path / "ray") == tree_hashes(out)


def _generate_cmd(out: Path, *extra: str) -> list[str]:
    c = CFG
    return [sys.executable, "-m", "tablesim.cli", "generate", "--out", str(out), "--num", str(c.num), "--preset",
            c.preset, "--seed", str(c.seed), "--shard-size", str(c.shard_size), "--split", c.split,
            "--width", str(c.camera["width"]), "--height", str(c.camera["height"]), "--fy", str(c.camera["fy"]),
            "--quiet", *extra]


def test_resume_after_a_kill_gives_the_same_bytes(one_worker, tmp_path):
    out, _ = one_worker
    target = tmp_path / "killed"
    proc = subprocess.Popen(_generate_cmd(target), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and len(list((target / "records").glob("0*.json"))) < 3:
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (target / "dataset.json").exists(), "killed too late to test resuming"
    with pytest.raises(ConfigError, match="--resume"):
        generate(target, CFG, show_progress=False)
    result = generate(target, CFG, resume=True, show_progress=False)
    assert result["run"]["rendered_shards"] < len(CFG.shards())
    for tmp in target.rglob("*.tmp"):  # a kill may leave a temporary file; it is never taken for a real one
        tmp.unlink()
    assert tree_hashes(target) == tree_hashes(out)


def test_resume_renders_again_samples_whose_files_are_missing_or_damaged(one_worker, tmp_path):
    out, _ = one_worker
    target = tmp_path / "damaged"
    shutil.copytree(out, target)
    rec1, rec6 = (json.loads((target / "records" / f"{i:07d}.json").read_text()) for i in (1, 6))
    (target / rec1["rgb"]).unlink()
    mask = target / rec6["objects"][2]["mask_visib"]
    mask.write_bytes(mask.read_bytes()[:40])
    result = generate(target, CFG, resume=True, show_progress=False)
    assert result["run"]["damaged_samples"] == [1, 6]
    assert result["run"]["rendered_samples"] == 2, "samples/s counts only the samples rendered in this run"
    assert "2 sample(s) rendered in this run" in format_summary(result)
    assert tree_hashes(target) == tree_hashes(out)


def test_records_list_their_files_and_the_manifest_its_stack(one_worker):
    out, _ = one_worker
    rec = json.loads((out / "records" / "0000000.json").read_text())
    masks = {o[k] for o in rec["objects"] for k in ("mask", "mask_visib")}
    assert set(rec["files"]) == {rec["rgb"], rec["depth"]} | masks
    digest = rec["files"][rec["rgb"]]
    assert digest == {"bytes": (out / rec["rgb"]).stat().st_size,
                      "sha256": hashlib.sha256((out / rec["rgb"]).read_bytes()).hexdigest()}
    manifest = json.loads((out / "dataset.json").read_text())
    assert manifest["stack"] == json.loads((out / "records" / "stack.json").read_text()) == stack()
    assert {"mujoco", "numpy", "opencv", "trimesh", "python"} <= set(manifest["stack"]["versions"])
    assert manifest["stack"]["gl_backend"] == os.environ["MUJOCO_GL"] and manifest["stack"]["gl_renderer"]


def test_written_files_have_the_umask_mode(tmp_path):
    code = ("import os, sys; os.umask(0o027); from tablesim.dataset.generate import GenerateConfig, generate; "
            "generate(sys.argv[1], GenerateConfig(num=1, preset='clutter', split='train=1', "
            f"camera={dict(SMALL_CAMERA)!r}), show_progress=False)")
    subprocess.run([sys.executable, "-c", code, str(tmp_path / "ds")], check=True, capture_output=True)
    modes = {p.stat().st_mode & 0o777 for p in (tmp_path / "ds").rglob("*") if p.is_file()}
    assert modes == {0o640}, "files get 0o666 less the umask, as open(..., 'w') gives them"


def test_cli_generate_writes_the_same_dataset(one_worker, tmp_path):
    out, _ = one_worker
    r = subprocess.run(_generate_cmd(tmp_path / "cli"), capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "instances per class" in r.stdout and "visible fraction" in r.stdout
    assert tree_hashes(tmp_path / "cli") == tree_hashes(out)


def test_bad_options_are_clear_errors(one_worker, tmp_path):
    out, _ = one_worker
    with pytest.raises(ConfigError, match="already holds a finished dataset"):
        generate(out, CFG, show_progress=False)
    with pytest.raises(ConfigError, match="different config"):
        generate(out, GenerateConfig(**{**CFG.as_dict(), "seed": 4, "formats": ("coco", "bop")}), resume=True,
                 show_progress=False)
    with pytest.raises(ConfigError, match="split"):
        GenerateConfig(split="train=0.5,val=0.2")
    with pytest.raises(ConfigError, match="formats"):
        GenerateConfig(formats=("coco", "yolo"))
    with pytest.raises(ConfigError, match="noise"):
        GenerateConfig(noise="laser")
    with pytest.raises(ConfigError, match="unknown preset"):
        generate(tmp_path / "x", GenerateConfig(preset="nope"), show_progress=False)
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "notes.txt").write_text("mine")
    with pytest.raises(ConfigError, match="new or empty"):
        generate(tmp_path / "busy", CFG, show_progress=False)


def test_noisy_depth_is_stored_and_the_clean_one_kept(tmp_path):
    import numpy as np

    from tablesim.codecs import png_to_depth
    from tablesim.io import read_json, read_png

    cfg = GenerateConfig(num=2, preset="thesis", seed=1, noise="kinect", keep_clean_depth=True, split="train=1",
                         camera=dict(SMALL_CAMERA))
    generate(tmp_path / "noisy", cfg, show_progress=False)
    rec = read_json(tmp_path / "noisy" / "records" / "0000000.json")
    noisy = png_to_depth(read_png(tmp_path / "noisy" / rec["depth"], "depth"), rec["depth_scale"])
    clean = png_to_depth(read_png(tmp_path / "noisy" / rec["depth_clean"], "depth"), rec["depth_scale"])
    both = (noisy > 0) & (clean > 0)
    diff = np.abs(noisy - clean)[both]
    assert both.mean() > 0.5 and 0 < np.median(diff) < 0.03
    assert (noisy == 0).sum() > (clean == 0).sum(), "kinect drops pixels at edges and grazing angles"


def test_reader_gives_back_what_was_rendered(one_worker):
    import numpy as np

    from tablesim.dataset.coco import load_coco
    from tablesim.dataset.reader import DatasetReader
    from tablesim.io import read_json

    out, _ = one_worker
    reader = DatasetReader(out)
    assert reader.splits == ["train", "val"]
    val = reader.split("val")
    assert len(val) == 2 and len(reader.split("train")) == 6
    coco = load_coco(out / "coco" / "val.json")
    for sample in val:
        rec = read_json(out / "records" / f"{sample.image_id - 1:07d}.json")
        assert rec["split"] == "val" and rec["im_id"] == sample.im_id
        assert sample.image_id in coco.imgs and coco.imgs[sample.image_id]["file_name"] == rec["rgb"]
        assert np.allclose(sample.camera.K.ravel(), rec["cam_K"])
        assert np.allclose(sample.camera.T_world_cam.ravel(), rec["T_world_cam"], atol=1e-6)
        for gt, obj in zip(sample.gts, rec["objects"], strict=True):
            assert gt.label == obj["label"] and gt.instance_id == obj["instance_id"]
            assert np.allclose(gt.T_cam_obj.ravel(), obj["T_cam_obj"], atol=1e-6)
            assert gt.mask_visib.sum() == obj["px_count_visib"] and gt.mask.sum() == obj["px_count_all"]
        assert sample.depth.dtype == np.float32 and sample.depth.max() < 7.0
