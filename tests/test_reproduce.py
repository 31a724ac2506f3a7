"""tools/reproduce.py: the seeds' published numbers are transcribed whole and verbatim, every row's command is one
the CLI takes, our numbers are read from the outputs as they are written, and a missing output reads "not run"."""

from __future__ import annotations

import csv
import importlib.util
import json
import shlex
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _load():
    spec = importlib.util.spec_from_file_location("reproduce", ROOT / "tools" / "reproduce.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["reproduce"] = module
    spec.loader.exec_module(module)
    return module


rp = _load()

#: what issue 22 item 1 names: thesis Tables 4.1-4.7 and Fig. 4.4; paper Tables 1, 2, the timing, Figs. 3, 7, 8
NAMED = {"4.1", "4.2", "4.3", "4.4", "4.5", "4.6", "4.7", "fig4.4", "T1", "T2", "timing", "fig3", "fig7", "fig8"}


def _seed(prefix: str) -> Path | None:
    for folder in (ROOT.parent / "shared" / "seeds", ROOT.parent.parent / "shared" / "seeds"):
        hits = sorted(folder.glob(f"{prefix}_*.txt")) if folder.is_dir() else []
        if hits:
            return hits[0]
    return None


def test_every_table_and_figure_the_issue_names_is_present():
    assert NAMED <= {t.key for t in rp.tables()}


@pytest.mark.parametrize("key, rows, columns", [
    ("4.3 t/R", 8, 11), ("4.3 AUC", 8, 10), ("4.5", 8, 10), ("4.6", 7, 2), ("4.4", 6, 3), ("4.7", 6, 9)])
def test_thesis_tables_are_transcribed_whole(key, rows, columns):
    table = rp.numbers(rp.THESIS_TABLES[key])
    assert len(table) == rows
    assert {len(v) for v in table.values()} == {columns}
    if key not in ("4.4", "4.7"):  # tables without gaps
        assert all(x is not None for v in table.values() for x in v)


@pytest.mark.parametrize("key, rows, columns", [("T1", 6, 4), ("T2", 4, 5)])
def test_paper_tables_are_transcribed_whole(key, rows, columns):
    table = rp.numbers(rp.PAPER_TABLES[key])
    assert len(table) == rows
    assert all(len(v) == columns and None not in v for v in table.values())


@pytest.mark.parametrize("key", ["4.3 t/R", "4.3 AUC", "4.5"])
def test_each_mean_row_is_the_mean_of_the_class_rows(key):
    """A typo in a transcribed cell shows as a mean row that no longer fits (the thesis rounds to 0.1)."""
    table = rp.numbers(rp.THESIS_TABLES[key])
    classes = [table[c] for c in rp.CLASSES]
    for j, mean in enumerate(table["mean"]):
        assert abs(sum(row[j] for row in classes) / len(classes) - mean) <= 0.15, (key, j)


def test_table_45_gives_five_networks_rates_and_the_thesis_standard_rate():
    rates = rp.seed_rates()
    assert len(rates) == 5 == len(rp.T45_NETWORKS)
    assert rates[0] == ("92.73", "0.16")


@pytest.mark.parametrize("prefix, tables", [("001", rp.THESIS_TABLES), ("000", rp.PAPER_TABLES)])
def test_transcribed_lines_appear_verbatim_in_the_seed_text(prefix, tables):
    path = _seed(prefix)
    if path is None:
        pytest.skip("the seed texts (../shared/seeds) are not beside this checkout")
    lines = set(path.read_text().splitlines())
    missing = [line for text in tables.values() for line in text.splitlines() if line not in lines]
    assert missing == []


def test_numbers_taken_from_the_seeds_prose_are_in_it():
    thesis, paper = _seed("001"), _seed("000")
    if thesis is None or paper is None:
        pytest.skip("the seed texts (../shared/seeds) are not beside this checkout")
    text = thesis.read_text()
    for value, _ in rp.SEED_TEXT["fig4.4"].values():
        assert f"{value}%" in text
    assert "for AUC metrics is 87.2%" in text and "<2cm metric is 95.1%" in text
    text = paper.read_text()
    assert "four times with Cup, four times with Cylinder, only two times with White box and zero times with Blue box" \
        in text
    assert rp.SEED_TEXT["fig8 > 0.9"] == {"cup": 4, "cylinder": 4, "white box": 2, "blue box": 0}
    assert "around 1 s for the original Mask R-CNN" in text and "An amount of 2 s is operated for 3D algorithms" in text


def test_every_row_and_need_names_a_step():
    steps = set(rp.STEPS)
    assert {r.step for t in rp.tables() for r in t.rows if r.step} <= steps
    assert set(rp.NEEDS) <= steps and {n for v in rp.NEEDS.values() for n in v} <= steps
    assert all(r.why_not for t in rp.tables() for r in t.rows if r.step is None)


def test_a_step_runs_after_what_it_needs():
    assert rp.chain("ld40") == ["thesis_test", "lowdata_train", "seg_ld40", "ld40"]
    assert rp.chain("t42_flip_heavy") == ["thesis_test", "segA", "segB", "seg_flip", "t42_flip_heavy"]


def test_every_tablesim_step_is_a_command_the_cli_takes():
    from tablesim.cli import build_parser

    parser = build_parser()
    for name, step in rp.STEPS.items():
        if step.argv[0] == "tablesim":
            args = parser.parse_args(list(step.argv[1:]))
            assert args.command == step.argv[1], name
            assert str(args.out) == step.out, name


def test_every_command_outputs_under_data_or_reads_the_code():
    for name, step in rp.STEPS.items():
        assert step.out.startswith("data/") or name == "augment", name
        assert shlex.split(step.command) == list(step.argv)


def _write_report(folder: Path, **sections) -> None:
    folder.mkdir(parents=True)
    (folder / "report.json").write_text(json.dumps(sections))


def _pose(adds_auc, lt_2cm, t_auc=None, r_auc=None):
    return {"adds_auc": adds_auc, "lt_2cm": lt_2cm, "t_auc": t_auc, "r_auc": r_auc}


def test_the_extractor_reads_a_hand_made_report(tmp_path):
    mesh = {"mean": _pose(95.04, 99.0, 96.0, 94.0), "all": _pose(95.5, 99.1),
            "per_class": {"cube": _pose(97.26, 100.0, 98.04, 96.96)}}
    _write_report(tmp_path / rp.STEPS["t43"].out, pose={"mesh_pose": mesh},
                  segmentation={"detection_rate": 98.6, "error_rate": 0.13})
    rows = {r.label: r for r in rp.table_43().rows}
    assert rp.cell(rows["mesh · cube"], tmp_path) == "t / R 98.0 / 97.0 · AUC / <2cm 97.3 / 100.0"
    assert rp.cell(rows["mesh · mean"], tmp_path) == "t / R 96.0 / 94.0 · AUC / <2cm 95.0 / 99.0"
    assert rp.cell(rows["particle 1s · cube"], tmp_path) == "t / R – · AUC / <2cm –"  # a stage not in it
    assert rp.cell(rows["Mask R-CNN / our segmenter: detection / error rate %"], tmp_path) == "98.60 / 0.13"


def test_the_offset_sweep_reads_the_stage_of_each_offset(tmp_path):
    pose = {f"{k}{o:+.3f}": {"mean": _pose(None, None, 60.0 + 100 * o, 90.0 if k == "mesh_pose" else None)}
            for k in ("mask_pose", "mesh_pose") for o in (-0.01, -0.005, 0.0, 0.015, 0.02, 0.03)}
    _write_report(tmp_path / rp.STEPS["t44"].out, pose=pose)
    rows = {r.label: r for r in rp.table_44().rows}
    assert rp.cell(rows["offset 0.02m"], tmp_path) == "mask t 62.0 · mesh t 62.0 · R 90.0"
    assert rp.cell(rows["offset -0.01m"], tmp_path) == "mask t 59.0 · mesh t 59.0 · R 90.0"


def test_paper_rows_read_our_classes_in_the_papers_order(tmp_path):
    per = {"box_small": 0.9, "cup": 0.6, "cylinder": 0.8, "box": 0.7}
    _write_report(tmp_path / rp.STEPS["p_learned_none"].out,
                  segmentation={"iou": {"mean": 0.75, "per_class": per},
                                "mask_ap": {"mAP": 0.5, "per_class": {"cup": 0.1, "box": 0.2, "cylinder": 0.3}}})
    t1 = {r.label: r for r in rp.table_t1().rows}
    assert rp.cell(t1["Mask RCNN (Resnet 101) ↔ ours `p_learned_none`"], tmp_path) == "0.600 / 0.700 / 0.800 / 0.900"
    t2 = {r.label: r for r in rp.table_t2().rows}
    assert rp.cell(t2["Mask RCNN (Resnet 101) ↔ ours `p_learned_none`"], tmp_path) == \
        "0.200 · 0.100 / 0.200 / 0.300 / –"  # mAP: the mean of the four classes' AP that exist


def test_lowdata_counts_read_the_coco_files(tmp_path):
    coco = tmp_path / "data" / "lowdata" / "train" / "coco"
    coco.mkdir(parents=True)
    cats = [{"id": 1, "name": "cube"}, {"id": 2, "name": "sphere"}]
    for split, labels in (("train", [1, 1, 2]), ("val", [2])):
        (coco / f"{split}.json").write_text(json.dumps(
            {"categories": cats, "annotations": [{"category_id": c} for c in labels]}))
    (coco.parent / "dataset.json").write_text("{}")
    rows = {r.label: r for r in rp.table_46().rows}
    assert rows["cube"].seed == "4 / 46"
    assert rp.cell(rows["cube"], tmp_path) == "0 / 2"
    assert rp.cell(rows["sphere"], tmp_path) == "1 / 1"


def test_per_sample_iou_counts_the_first_fifty_objects_of_a_class(tmp_path):
    folder = tmp_path / rp.STEPS["p_learned_none"].out
    folder.mkdir(parents=True)
    (folder / "report.json").write_text("{}")
    with open(folder / "instances.csv", "w", newline="") as f:
        w = csv.DictWriter(f, ["stage", "label", "iou"])
        w.writeheader()
        w.writerows([{"stage": "segmentation", "label": "cup", "iou": v} for v in [0.95] * 3 + [0.5] * 60])
        w.writerow({"stage": "segmentation", "label": "cup", "iou": 0.99})  # the 64th: left out
        w.writerow({"stage": "mask_pose", "label": "cup", "iou": 0.99})
    rows = {r.label: r for r in rp.table_fig8().rows}
    assert rows["cup: samples with IoU > 0.9, network masks"].seed == "4 of 50"
    assert rp.cell(rows["cup: samples with IoU > 0.9, network masks"], tmp_path) == "3 of 50"


def test_a_missing_output_reads_not_run_beside_its_command(tmp_path):
    text = "\n".join(rp.render_table(rp.table_43(), tmp_path))
    assert f"| {rp.NOT_RUN} |" in text
    assert rp.STEPS["t43"].command in text and rp.STEPS["thesis_test"].command in text
    assert "not run, about" in text
    assert not list((tmp_path / "docs").glob("*.png")) if (tmp_path / "docs").exists() else True


def test_a_seed_experiment_that_cannot_be_repeated_says_why(tmp_path):
    text = "\n".join(rp.render_table(rp.table_47(), tmp_path))
    assert "cannot be repeated here" in text and "ycbv" in text


def test_table_41_reads_our_augmentation_presets():
    rows = {r.label: r for r in rp.table_41().rows}
    assert rp.cell(rows["flip horizontal"], ROOT) == "HorizontalFlip p 0.5 / HorizontalFlip p 0.5"
    medium, heavy = rp.cell(rows["elastic trans."], ROOT).split(" / ")
    assert medium == "–" and heavy.startswith("ElasticTransform")


def _t43_report(root: Path, auc: float) -> None:
    mesh = {"mean": _pose(auc, 99.0, 96.0, 94.0), "all": _pose(auc, 99.1), "per_class": {}}
    _write_report(root / rp.STEPS["t43"].out, pose={"mesh_pose": mesh},
                  segmentation={"detection_rate": 98.6, "error_rate": 0.13})


def test_a_cell_outlives_its_output_in_the_cache_with_its_provenance(tmp_path):
    _t43_report(tmp_path, 95.04)
    row = next(r for r in rp.table_43().rows if r.label == "mesh · mean")
    results = rp.Results(tmp_path)
    assert results.cell(rp.table_43(), row) == "t / R 96.0 / 94.0 · AUC / <2cm 95.0 / 99.0"
    assert "before runs were recorded" in results.provenance("t43")  # no provenance file: said so
    results.save()
    import shutil

    shutil.rmtree(tmp_path / "data")
    assert rp.cell(row, tmp_path) == rp.NOT_RUN  # the outputs alone: gone
    again = rp.Results(tmp_path)
    assert again.state("t43") == "cached"
    text = "\n".join(rp.render_table(rp.table_43(), tmp_path, again))
    assert "| t / R 96.0 / 94.0 · AUC / <2cm 95.0 / 99.0 |" in text
    assert f"`t43` (cached in {rp.CACHE}" in text
    assert "`thesis_test` (not run" in text  # a dataset never made is not cached
    assert rp.to_run(["t43"], again) == []  # a cached step is not run again


def test_a_cached_cell_lapses_when_its_command_or_checkpoint_changes(tmp_path, monkeypatch):
    (tmp_path / "assets" / "models").mkdir(parents=True)
    (tmp_path / rp.SHIPPED).write_bytes(b"weights 1")
    _t43_report(tmp_path, 95.04)
    t = rp.table_43()
    row = next(r for r in t.rows if r.label == "mesh · mean")
    results = rp.Results(tmp_path)
    results.cell(t, row)
    results.save()
    import shutil

    shutil.rmtree(tmp_path / "data")
    assert rp.Results(tmp_path).cell(t, row) != rp.NOT_RUN
    (tmp_path / rp.SHIPPED).write_bytes(b"weights 2")  # t43 runs the default (shipped) checkpoint
    assert rp.Results(tmp_path).cell(t, row) == rp.NOT_RUN
    (tmp_path / rp.SHIPPED).write_bytes(b"weights 1")
    step = rp.STEPS["thesis_test"]  # a step t43 needs
    monkeypatch.setitem(rp.STEPS, "thesis_test", rp.Step((*step.argv, "--noise", "kinect"), step.out, step.done, 1))
    lapsed = rp.Results(tmp_path)
    assert lapsed.cell(t, row) == rp.NOT_RUN
    assert rp.to_run(["t43"], lapsed) == ["thesis_test", "t43"]
    lapsed.save()
    assert "t43" not in json.loads((tmp_path / rp.CACHE).read_text())["steps"]  # a lapsed entry is dropped


def test_run_step_records_the_code_version_machine_and_time(tmp_path, monkeypatch):
    monkeypatch.setitem(rp.STEPS, "toy", rp.Step(
        ("python", "-c", "import pathlib; pathlib.Path('data/toy').mkdir(parents=True); "
                         "pathlib.Path('data/toy/done').write_text('1')"), "data/toy", "data/toy/done", 0))
    rp.run_step("toy", tmp_path)
    prov = json.loads((tmp_path / rp.PROVENANCE / "toy.json").read_text())
    assert prov["command"] == rp.STEPS["toy"].command and prov["code"] == "unknown"  # tmp_path is no git checkout
    assert prov["seconds"] > 0 and "cores" in prov["machine"]
    assert rp.Results(tmp_path).provenance("toy").startswith("code unknown, ")
    assert "resumed" not in rp.Results(tmp_path).provenance("toy")
    (tmp_path / rp.PROVENANCE / "toy.json").write_text(json.dumps({**prov, "resumed": True}))
    assert "for its last part (resumed)" in rp.Results(tmp_path).provenance("toy")  # its time: the last part


def test_the_visibility_breakdown_counts_misses_and_wrong_classes_per_bin(tmp_path):
    from report_segmenter import by_visibility, errors_summary

    rows = [("cube", "cube", True, 1.0), ("cube", "box_small", True, 1.0), ("cube", "", False, 0.95),
            ("cup", "", False, 0.2), ("cup", "cup", True, 0.5), ("jug", "cup", True, 2 / 3)]
    with open(tmp_path / "instances.csv", "w", newline="") as f:
        w = csv.DictWriter(f, ["stage", "label", "predicted", "detected", "visib_fract"])
        w.writeheader()
        w.writerows([{"stage": "segmentation", "label": a, "predicted": b, "detected": d, "visib_fract": v}
                     for a, b, d, v in rows])
        w.writerow({"stage": "mask_pose", "label": "cube", "predicted": "cube", "detected": False, "visib_fract": 1})
    assert by_visibility(str(tmp_path)) == [(1, 1, 0), (1, 0, 0), (1, 0, 1), (3, 1, 1)]
    assert errors_summary(str(tmp_path)).startswith("2 missed (1 of them under 67% visible); 2 wrong")


def test_an_interrupted_training_step_resumes(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(rp.subprocess, "run", lambda argv, **kw: calls.append(argv))
    monkeypatch.setattr(rp, "code_version", lambda root: "abc1234")
    step = rp.STEPS["seg_ld20"]
    (tmp_path / step.out).parent.mkdir(parents=True)
    (tmp_path / step.out).write_bytes(b"epoch 3")  # the checkpoint of an unfinished run, no classifier record
    rp.run_step("seg_ld20", tmp_path)
    assert calls[0][-1] == "--resume" and calls[0][1:-1] == list(step.argv[1:])
    assert json.loads((tmp_path / rp.PROVENANCE / "seg_ld20.json").read_text())["resumed"] is True


def test_segmenter_misses_sorts_a_miss_by_its_best_prediction():
    import numpy as np

    spec = importlib.util.spec_from_file_location("segmenter_misses", ROOT / "tools" / "segmenter_misses.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    miss_kind = module.miss_kind
    a, b = np.zeros((20, 20), bool), np.zeros((20, 20), bool)
    a[2:10, 2:10], b[2:10, 10:18] = True, True
    both = a | b
    left_half = np.zeros((20, 20), bool)
    left_half[2:10, 2:5] = True
    assert miss_kind(a, [b], [both]) == "merged"
    assert miss_kind(a, [b], [left_half, b]) == "split"
    grown = np.zeros((20, 20), bool)
    grown[0:12, 0:11] = True  # covers all of a (IoU 64 / 132 < 0.5) and 8 of b's 64 pixels
    assert miss_kind(a, [b], [grown]) == "poor"
    assert miss_kind(a, [b], [b]) == "absent" and miss_kind(a, [b], []) == "absent"

    # where a merged object's pixels vote: a's pixels at its own centre (5.5, 5.5), 8 px from b's kept peak
    yy, xx = np.mgrid[0:20, 0:20].astype(float)
    offset = np.stack([5.5 - yy, 5.5 - xx])
    centre = np.zeros((20, 20))
    centre[5, 5], centre[5, 13] = 0.15, 1.0
    own, kept, peak = module.vote_evidence(a, both, centre, offset, np.array([[5, 13]]))
    assert own == pytest.approx(0.0) and kept == pytest.approx(np.hypot(0.5, 7.5)) and peak == 0.15
    assert module.vote_evidence(a, np.zeros_like(a), centre, offset, np.array([[5, 13]])) is None
    assert module.vote_evidence(a, both, centre, offset, np.zeros((0, 2)))[1] == float("inf")


def test_classifier_sizes_measures_how_much_a_classifier_reads_the_size():
    import numpy as np
    import torch

    spec = importlib.util.spec_from_file_location("classifier_sizes", ROOT / "tools" / "classifier_sizes.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)

    from types import SimpleNamespace

    class BySize(torch.nn.Module):  # class 0 below 6.4 cm of the largest extent it reads, class 1 above
        def __init__(self, sizes="concat"):
            super().__init__()
            self.config = SimpleNamespace(extended=sizes == "branch")
            self.index = module.ERODED_EXTENTS if sizes == "branch" else module.PLAIN_EXTENTS

        def forward(self, window, sizes):
            e = sizes[:, self.index] - 0.064
            return torch.stack([-500 * e, 500 * e], 1)

    class ByWindow(BySize):  # reads the window only
        def forward(self, window, sizes):
            m = window[:, 0].mean((1, 2))
            return torch.stack([m, -m], 1)

    wins, sizes = np.random.default_rng(0).random((5, 6, 8, 8), np.float32), np.full((5, 11), 0.05, np.float32)
    assert module.size_gain(BySize(), wins, sizes, 1, 0.068, 0.060) > 0.9
    assert module.size_gain(BySize(), wins, sizes, 0, 0.060, 0.068) > 0.9
    assert module.size_gain(BySize("branch"), wins, sizes, 1, 0.068, 0.060) > 0.9  # the eroded extent it reads
    assert module.size_gain(ByWindow(), wins, sizes, 1, 0.068, 0.060) == 0.0


def test_class_fit_rules_count_what_they_mend_and_break():
    spec = importlib.util.spec_from_file_location("class_fit", ROOT / "tools" / "class_fit.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)

    def row(truth, p1, p2, fit1, fit2, status1="ok"):
        return {"truth": truth, "first": "cube", "second": "box_small", "p1": p1, "p2": p2, "fit1": fit1,
                "fit2": fit2, "status1": status1, "status2": "ok"}

    rows = [row("box_small", 0.6, 0.4, 0.70, 0.95),  # wrong, the second class fits much better: mended
            row("cube", 0.6, 0.3, 0.90, 0.93),  # right, the second fits a little better: broken at delta 0
            row("cube", 0.9, 0.05, 0.50, 0.99, status1="did_not_converge"),  # right, hardly in doubt
            row("lego_toy", 0.5, 0.4, 0.50, 0.90)]  # wrong, and the second class is wrong too
    assert module.rule_outcome(rows, 0.5, 0.0) == (3, 1, 1)
    assert module.rule_outcome(rows, 0.5, 0.1) == (3, 1, 0)
    assert module.rule_outcome(rows, 0.02, 0.1) == (4, 1, 1)  # the third row is checked now
    # log p + lam x fit: at lam 1 the classifier's odds win everywhere (first row: log 0.6 + 0.70 > log 0.4 +
    # 0.95); at lam 8 the fits decide the first row (mended) and the third (broken: 8 x 0.49 > log 18)
    assert module.combined_outcome(rows, 1.0, False) == (0, 0)
    assert module.combined_outcome(rows, 8.0, False) == (1, 1)
    assert module.combined_outcome(rows, 8.0, True) == (1, 0)  # the unconverged fit is not trusted
