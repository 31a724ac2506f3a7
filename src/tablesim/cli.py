"""The ``tablesim`` console script.

tablesim show --preset thesis --seed 0 --out preview.png
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from tablesim.camera import CAMERA_MODELS, CameraConfig, camera_fields
from tablesim.errors import ConfigError, TablesimError
from tablesim.perception import stages


def _camera_overrides(args: argparse.Namespace) -> dict:
    """``--camera`` (a named camera, a BOP camera.json or a YAML camera block: ``camera.camera_fields``) and the
    ``--width/--height/--fy`` given, as keys replacing the preset's camera block (``CameraConfig`` fields). With
    ``--camera``, a new ``--width/--height`` without ``--fy`` scales that camera (the same field of view). A value
    given as 0 or below is kept, so the camera refuses it (it is not taken for "not given")."""
    size = {k: v for k, v in (("width", args.width), ("height", args.height), ("fy", args.fy)) if v is not None}
    if getattr(args, "camera", None) is None:
        return size
    fields = camera_fields(args.camera)
    if {"width", "height"} & set(size) and "fy" not in size:
        c = CameraConfig(**fields)
        s = c.scaled(size.get("width", c.width), size.get("height", c.height))
        return {**fields, **{k: getattr(s, k) for k in ("width", "height", "fx", "fy", "cx", "cy")}}
    return {**fields, **size}


def _rerun_log(args: argparse.Namespace, application: str, catalog=None):
    """A ``tablesim.rerun_log.RerunLog`` when ``--rerun`` (spawn a viewer) or ``--rrd FILE`` (write, headless)
    is given, else None; opened before any long work, so a missing rerun SDK or an unwritable file fails first."""
    if not (args.rerun or args.rrd):
        return None
    from tablesim.catalog import load_catalog
    from tablesim.rerun_log import RerunLog, open_stream

    return RerunLog(open_stream(application, args.rrd, spawn=args.rerun), catalog or load_catalog(),
                    compress=args.compress)


_CAMERA_HELP = (f"the camera: a named one ({', '.join(CAMERA_MODELS)}), a BOP camera.json or a YAML camera block; any "
                "K (fx != fy, off-centre principal point) renders exactly")


def _add_rerun_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--rerun", action="store_true", help="log to a rerun viewer it spawns (pip install "
                        "'tablesim[viewer]')")
    parser.add_argument("--rrd", default=None, help="log to this rerun recording file (.rrd; headless)")
    parser.add_argument("--compress", action="store_true", help="rerun images as PNG (depth to 1 mm): smaller "
                        "files, slower logging")


def _cmd_view(args: argparse.Namespace) -> int:
    from tablesim.dataset.reader import DatasetReader
    from tablesim.io import read_json
    from tablesim.rerun_log import log_dataset

    reader = DatasetReader(args.dir)
    splits = [s.strip() for s in args.split.split(",") if s.strip()] if args.split else None
    limit = args.limit
    if args.report:
        config = read_json(f"{args.report}/report.json").get("config", {})
        splits = splits or [config.get("split", "val")]
        limit = limit if limit is not None else config.get("limit")
    args.rerun = args.rerun or not args.rrd  # no file: show it in a viewer
    log = _rerun_log(args, "tablesim view", reader.catalog)
    counts = log_dataset(log, reader, splits, limit, args.report)
    log.close()
    where = args.rrd if args.rrd else "the viewer"
    print(f"logged {', '.join(f'{n} {s} images' for s, n in counts.items())} to {where}")
    return 0


def _cmd_show(args: argparse.Namespace) -> int:
    from tablesim.io import write_png
    from tablesim.presets import load_preset
    from tablesim.render import Renderer
    from tablesim.scene import sample_scene
    from tablesim.seeding import sample_rng
    from tablesim.viz import contact_sheet

    overrides = {}
    if args.num is not None:
        overrides.update(num_objects=args.num, exact=True)
    preset = load_preset(args.preset, camera=_camera_overrides(args), **overrides)
    if args.samples != 1:
        return _show_samples(preset, args)
    t0 = time.perf_counter()
    scene = sample_scene(preset, sample_rng(args.seed, args.index))
    intr = scene.intrinsics
    with Renderer(intr.width, intr.height) as renderer:
        frame = renderer.render(scene)
    sheet = contact_sheet(frame, [0.5 * o.cls.diameter for o in scene.objects])
    path = write_png(args.out, sheet)
    print(
        f"wrote {path} ({preset.name}, seed {args.seed}, {len(frame.objects)} objects, "
        f"{time.perf_counter() - t0:.2f} s)"
    )
    for o, so in zip(frame.objects, scene.objects):
        t = o.T_cam_obj[:3, 3]
        look = f"hue {o.hue:5.1f}" if so.appearance == "hue" else so.appearance
        print(
            f"  {o.instance_id:2d} {o.label:10s} {look}  visib {o.visib_fract:.2f}  "
            f"t_cam = ({t[0]:+.3f}, {t[1]:+.3f}, {t[2]:.3f}) m"
        )
    return 0


def _show_samples(preset, args: argparse.Namespace) -> int:
    """``show --samples N``: the rgb of samples ``index .. index + N - 1`` in a grid of 4 columns."""
    from tablesim.io import write_png
    from tablesim.render import Renderer
    from tablesim.scene import sample_scene
    from tablesim.seeding import sample_rng
    from tablesim.viz import tile

    if args.samples < 1:
        raise ConfigError(f"expected --samples >= 1, found {args.samples}")
    t0 = time.perf_counter()
    intr = preset.intrinsics()
    images = []
    with Renderer(intr.width, intr.height) as renderer:
        for i in range(args.index, args.index + args.samples):
            images.append(renderer.render(sample_scene(preset, sample_rng(args.seed, i))).rgb)
    path = write_png(args.out, tile(images, min(4, len(images))))
    print(f"wrote {path} ({preset.name}, seed {args.seed}, samples {args.index}..{args.index + args.samples - 1}, "
          f"{time.perf_counter() - t0:.2f} s)")
    return 0


def _cmd_generate(args: argparse.Namespace) -> int:
    from tablesim.dataset.generate import GenerateConfig, format_summary, generate

    camera = _camera_overrides(args)
    cfg = GenerateConfig(
        num=args.num, preset=args.preset, seed=args.seed, split=args.split,
        formats=tuple(f.strip() for f in args.format.split(",") if f.strip()), noise=args.noise,
        keep_clean_depth=args.keep_clean_depth, polygons=args.polygons, shard_size=args.shard_size, camera=camera,
    )
    try:
        result = generate(args.out, cfg, workers=args.workers, backend=args.backend, ray_address=args.ray_address,
                          resume=args.resume, show_progress=not args.quiet,
                          allow_other_versions=args.allow_other_versions)
    except KeyboardInterrupt:
        print(f"\ninterrupted: finished samples are kept; continue with the same command plus --resume "
              f"(tablesim generate --out {args.out} ... --resume)", file=sys.stderr)
        return 130
    print(format_summary(result))
    print(f"wrote {args.out}/dataset.json and {args.out}/{result['files']['preview']}")
    return 0


def _cmd_check(args: argparse.Namespace) -> int:
    from tablesim.dataset.check import run_check

    if args.max_problems is not None and args.max_problems < 1:
        raise ConfigError(f"expected --max-problems >= 1 (or no --max-problems for no limit), found "
                          f"{args.max_problems}")
    return run_check(args.dir, args.max_problems)


def _cmd_export(args: argparse.Namespace) -> int:
    splits = [s.strip() for s in args.split.split(",") if s.strip()] if args.split else None
    if args.format == "mcap":
        from tablesim.ros.mcap import export_mcap

        result = export_mcap(args.dir, args.out, splits, hz=args.hz, points=args.points)
        counts = ", ".join(f"{split} {n}" for split, n in result["splits"].items())
        print(f"wrote {result['path']} ({result['frames']} frames: {counts})")
        return 0
    from tablesim.dataset.yolo import export_yolo

    result = export_yolo(args.dir, args.out, splits)
    for split, n in result["splits"].items():
        print(f"{split}: {n['images']} images, {n['instances']} instances")
    print(f"wrote {args.out}/images, {args.out}/labels and {result['data_yaml']}")
    return 0


def _num(x, digits: int) -> str:
    """A report number (None where it is undefined, e.g. the error rate with nothing detected) for the console."""
    return "n/a" if x is None else f"{x:.{digits}f}"


def _floats(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError as exc:
        raise TablesimError(f"expected comma-separated numbers, found {text!r}") from exc


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from tablesim.eval.harness import EvalConfig, evaluate, evaluate_results
    from tablesim.eval.report import bop_dataset_name, results_filename

    if args.poses:
        from tablesim.eval.bop_results import evaluate_poses

        if args.overlays:
            raise TablesimError("--overlays draws the stages' detections and poses; --poses runs no stage")
        sc = evaluate_poses(args.poses, args.out, data=args.data, bop=args.bop, split=args.split,
                            with_vsd=not args.no_vsd, check=not args.skip_check,
                            show_progress=not args.quiet)["bop_results"]
        vsd = "-" if sc["ar_vsd"] is None else f"{sc['ar_vsd']:.3f}"
        print(f"AR {sc['ar']:.3f} (VSD {vsd}, MSSD {sc['ar_mssd']:.3f}, MSPD {sc['ar_mspd']:.3f}) over "
              f"{sc['targets']} targets, {sc['average_time_per_image']:.3f} s per image; wrote {args.out}/report.md, "
              "report.json")
        return 0
    args.split = args.split or "val"
    if args.results and args.segmenter != "results":
        if args.segmenter is not None or args.score_threshold != 0.0:
            raise TablesimError(f"--results alone scores the file's mask AP; to run stages on its masks use "
                                f"--segmenter results (found --segmenter {args.segmenter}, --score-threshold "
                                f"{args.score_threshold})")
        given = [f"--{n}" for n in ("refine", "pose", "tracker") if getattr(args, n) is not None]
        if given:
            raise TablesimError(f"--results alone runs no stage, so {', '.join(given)} would do nothing: add "
                                "--segmenter results to refine, pose and track the file's masks")
        if args.bop:
            raise TablesimError("--results (COCO results) is scored against a tablesim dataset (--data) only")
        if args.overlays:
            raise TablesimError("--overlays draws the stages' detections and poses; --results runs no stage")
        ap = evaluate_results(args.data, args.split, args.results, args.out,
                              check=not args.skip_check)["segmentation"]["mask_ap"]
        print(f"mask mAP {ap['mAP']:.3f}, AP50 {ap['AP50']:.3f}, AP75 {ap['AP75']:.3f}; wrote {args.out}/report.json")
        return 0

    pose = args.pose or "mask"
    cfg = EvalConfig(
        data=args.data, bop=args.bop, split=args.split, segmenter=args.segmenter or "gt", checkpoint=args.checkpoint,
        refine=args.refine or "none", results=args.results, score_threshold=args.score_threshold,
        pose=tuple(p.strip() for p in pose.split(",") if p.strip()), tracker=args.tracker or "none",
        track_seconds=_floats(args.track_seconds), motion=args.motion, reinit=not args.no_reinit,
        noise=args.noise, augment=args.augment,
        offsets=_floats(args.offset), seed=args.seed, limit=args.limit, check=not args.skip_check,
    )
    log = _rerun_log(args, "tablesim evaluate")
    report = evaluate(cfg, args.out, workers=args.workers, show_progress=not args.quiet, overlays=args.overlays)
    seg = report["segmentation"]
    print(f"detection rate {_num(seg['detection_rate'], 2)} %, error rate {_num(seg['error_rate'], 2)} %, "
          f"mask mAP {_num(seg['mask_ap']['mAP'], 3)}, mean IoU {_num(seg['iou']['mean'], 3)}")
    for stage, sc in report["pose"].items():
        m = sc["mean"]
        print(f"{stage}: t {_num(m['t_auc'], 1)}" + (f", ADD-S AUC {_num(m['adds_auc'], 1)}, <2cm "
                                                      f"{_num(m['lt_2cm'], 1)}" if m["adds_auc"] is not None else ""))
    bop_files = "".join(f", {results_filename(stage, args.split, bop_dataset_name(cfg))}" for stage in report["pose"])
    drawn = f", overlays/ ({min(args.overlays, report['images'])} images)" if args.overlays else ""
    print(f"wrote {args.out}/report.md, report.json, curves.png, instances.csv{bop_files}{drawn}")
    if log is not None:
        _log_evaluation(log, cfg, args)
    return 0


def _log_evaluation(log, cfg, args: argparse.Namespace) -> None:
    """Replay the evaluated images with the report's estimates and per-object errors into ``log``."""
    from tablesim.dataset.bop_input import eval_catalog
    from tablesim.eval.harness import open_split
    from tablesim.eval.report import bop_dataset_name
    from tablesim.rerun_log import RerunLog, log_split, report_stages

    log = RerunLog(log.stream, eval_catalog(cfg.bop), log.compress) if cfg.bop else log
    n = log_split(log, open_split(cfg), cfg.limit, args.out, report_stages(args.out, cfg.split, bop_dataset_name(cfg)))
    log.close()
    print(f"logged {n} images to {args.rrd or 'the viewer'}")


def _cmd_env_demo(args: argparse.Namespace) -> int:
    from tablesim.envs.demo import run_env_demo

    log = _rerun_log(args, "tablesim env-demo")
    on_step = None
    if log is not None:
        from tablesim.rerun_log import log_env_step

        def on_step(step, env, info, reward):
            log_env_step(log, step, env.frame, info, reward)

    result = run_env_demo(args.policy, episodes=args.episodes, out=args.out, seed=args.seed,
                          width=args.width, height=args.height, max_steps=args.max_steps, on_step=on_step,
                          record=args.record, record_points=args.points, robot=args.robot)
    if log is not None:
        log.close()
    print(f"wrote {result['path']} ({result['frames']} frames; successes: {result['successes']})")
    if result["record"] is not None:
        print(f"wrote {result['record']} (ROS 2 messages, MCAP)")
    return 0


def _cmd_track_demo(args: argparse.Namespace) -> int:
    from tablesim.eval.track_demo import run_track_demo

    trackers = tuple(t.strip() for t in args.tracker.split(",") if t.strip())
    if not trackers:
        raise ConfigError(f"expected --tracker {_listed('tracker')} or several comma-separated, found "
                          f"{args.tracker!r}")
    for t in trackers:
        stages.validate("tracker", t)
    log = _rerun_log(args, "tablesim track-demo")
    on_frame = None
    if log is not None:
        from tablesim.rerun_log import log_track_step

        def on_frame(t, frame, estimates):
            log_track_step(log, t, frame, estimates)

    result = run_track_demo(args.out, trackers, args.preset, args.seed, args.motion, args.seconds, args.hz,
                            args.segmenter, args.width, args.height, on_frame=on_frame, record=args.record,
                            record_points=args.points)
    if log is not None:
        log.close()
    again = ", ".join(f"{k} {v}" for k, v in result["reinitialized"].items())
    print(f"wrote {result['path']} ({result['frames']} frames; re-initialisations: {again})")
    if result["record"] is not None:
        print(f"wrote {result['record']} (ROS 2 messages, MCAP)")
    return 0


def _cmd_collect(args: argparse.Namespace) -> int:
    from tablesim.envs.record import collect

    result = collect(args.out, args.policy, episodes=args.episodes, seed=args.seed, obs_mode=args.obs_mode,
                     width=args.width, height=args.height, max_steps=args.max_steps, preset=args.preset,
                     compression=args.compression)
    ok = sum(result["successes"])
    print(f"wrote {result['path']} ({result['episodes']} episodes, {result['steps']} steps; "
          f"successes: {ok}/{len(result['successes'])})")
    return 0


def _cmd_replay(args: argparse.Namespace) -> int:
    from tablesim.envs.record import replay

    demos = None if args.demo is None else [d.strip() for d in args.demo.split(",") if d.strip()]
    result = replay(args.file, demos, render=args.render, check_versions=not args.allow_other_versions)
    bad = 0
    for name, r in result["demos"].items():
        frames = {True: "equal", False: f"differ from step {r['first_frame_mismatch']}", None: "not recorded"}
        states = "equal" if r["states_equal"] else f"differ from step {r['first_state_mismatch']}"
        print(f"{name}: {r['steps']} steps; states {states} (bit for bit); frames {frames[r['frames_equal']]}")
        bad += (not r["states_equal"]) + (r["frames_equal"] is False)
    if result["render"] is not None:
        print(f"wrote {result['render']}")
    return 1 if bad else 0


def _cmd_teleop(args: argparse.Namespace) -> int:
    from tablesim.envs.teleop import run_teleop

    result = run_teleop(args.preset, arm=args.arm, record=args.record, image=args.image, keys=args.keys,
                        seed=args.seed, width=args.width, height=args.height, ui=args.ui)
    if result["ui"] == "keys":
        from tablesim.envs.teleop import status_line

        print(status_line(result["last"]))
    print(f"teleop ({result['ui']}): {result['steps']} steps in {result['episodes']} episodes")
    if result["image"] is not None:
        print(f"wrote {result['image']}")
    if result["record"] is not None:
        print(f"wrote {result['record']} (replay: tablesim replay {result['record']})")
    return 0


def _cmd_ros2(args: argparse.Namespace) -> int:
    from tablesim.ros import node

    if args.publish:
        steps = node.run_publish(args.policy, episodes=args.episodes, seed=args.seed, width=args.width,
                                 height=args.height, max_steps=args.max_steps, realtime=not args.fast,
                                 points=args.points)
        print(f"published {steps} steps")
        return 0
    node.run_subscribe(args.segmenter, None if args.tracker == "none" else args.tracker, seed=args.seed)
    return 0


def _cmd_train(args: argparse.Namespace) -> int:
    from tablesim.learn.cli import main_train

    return main_train(args)


BUILTIN_CATALOG = "builtin"


def _catalog_dir(args: argparse.Namespace):
    """``--catalog`` as a folder; None (tablesim's built-in catalog) for ``builtin``."""
    return None if args.catalog == BUILTIN_CATALOG else args.catalog


def _cmd_objects_add(args: argparse.Namespace) -> int:
    from tablesim.objects.importer import add_objects

    t0 = time.perf_counter()
    names = add_objects(args.paths, args.catalog, names=args.name, units=args.units, symmetry=args.symmetry,
                        collision=_collision_config(args), origin=args.origin)
    print(f"imported {', '.join(names)} into {args.catalog} ({time.perf_counter() - t0:.2f} s)")
    return _print_catalog(args.catalog, names)


def _cmd_objects_import_bop(args: argparse.Namespace) -> int:
    from tablesim.objects.importer import import_bop

    t0 = time.perf_counter()
    names = import_bop(args.models_dir, args.catalog, collision=_collision_config(args))
    print(f"imported {len(names)} BOP models into {args.catalog} ({time.perf_counter() - t0:.2f} s)")
    return _print_catalog(args.catalog, names)


def _collision_config(args: argparse.Namespace):
    from tablesim.objects.collision import CollisionConfig

    return CollisionConfig(mode=args.collision, concavity=args.concavity, max_faces=args.max_faces)


def _add_collision_options(parser) -> None:
    from tablesim.objects.collision import COLLISION_MODES, CollisionConfig

    default = CollisionConfig()
    parser.add_argument("--collision", choices=list(COLLISION_MODES), default=default.mode,
                        help="physics shape: hull (MuJoCo's convex hull: a bowl is solid), decomposed (convex parts "
                        "by CoACD: hollow to physics), auto (decomposed when the hull lies farther than --concavity "
                        "from the mesh; default)")
    parser.add_argument("--concavity", type=float, default=default.concavity, help="auto's threshold, a fraction of "
                        f"the bounding-box diagonal (default {default.concavity:g})")
    parser.add_argument("--max-faces", type=int, default=default.max_faces, help="a mesh with more faces is "
                        "simplified to this many for rendering and physics; the original is kept for models/ and "
                        f"metrics (default {default.max_faces})")


def _cmd_objects_list(args: argparse.Namespace) -> int:
    return _print_catalog(_catalog_dir(args))


def _print_catalog(folder, only=None) -> int:
    from tablesim.catalog import load_catalog

    catalog = load_catalog(folder)
    print(f"{'id':>3} {'name':16s} {'size (mm)':>20s} {'sym':>9s} {'poses':>5s}  file origin (mm)  sets")
    for c in catalog:
        if only is not None and c.name not in only:
            continue
        size = "x".join(f"{v:.0f}" for v in np.asarray(c.extents) * 1000)
        sym = f"{len(c.symmetries_discrete) - 1}d{len(c.symmetries_continuous)}c"
        origin = ", ".join(f"{v:+.1f}" for v in np.asarray(c.T_obj_file)[:3, 3] * 1000)
        open_ = ("" if c.watertight else " (open mesh)") + (f" ({len(c.collision_parts)} convex parts)"
                                                              if c.collision == "decomposed" else "")
        print(f"{c.category_id:3d} {c.name:16s} {size:>20s} {sym:>9s} {len(c.stable_poses):5d}  ({origin})  "
              f"{','.join(c.sets)}{open_}")
    return 0


def _cmd_objects_show(args: argparse.Namespace) -> int:
    from tablesim.catalog import load_catalog
    from tablesim.io import write_png
    from tablesim.objects.preview import render_class

    cls = load_catalog(_catalog_dir(args)).get(args.name)
    print(f"wrote {write_png(args.out, render_class(cls))} ({cls.name}: 4 views, {len(cls.stable_poses)} stable poses)")
    return 0


def _add_objects_parser(sub) -> None:
    from tablesim.objects.importer import SYMMETRY_MODES, UNITS

    objects = sub.add_parser("objects", help="your own objects: import meshes or a BOP model set into a catalog "
                             "folder, list it, picture one class")
    osub = objects.add_subparsers(dest="objects_command", required=True)
    where = "the catalog folder (made when missing; name it in a preset as catalog: DIR)"
    add = osub.add_parser("add", help="import mesh files (OBJ, PLY, STL, GLB/glTF, OFF)")
    add.add_argument("paths", nargs="+", metavar="PATH")
    add.add_argument("--name", action="append", default=None, help="class name, once per PATH (default: file stem)")
    add.add_argument("--units", choices=list(UNITS), default="m", help="the files' length unit (default m)")
    add.add_argument("--symmetry", choices=list(SYMMETRY_MODES), default="auto",
                     help="auto: detect rotations that map the mesh onto itself and a z axis of revolution")
    add.add_argument("--catalog", default="catalog", help=f"{where}; default ./catalog")
    add.add_argument("--origin", choices=["centre", "keep"], default="centre",
                     help="centre: re-centre on the bounding box, poses stay those of the file (file_origin); keep: "
                          "a mesh already centred keeps its coordinates (refused when it is not)")
    _add_collision_options(add)
    add.set_defaults(func=_cmd_objects_add)
    bop = osub.add_parser("import-bop", help="import a BOP models/ or models_eval/ folder (mm, models_info.json), "
                          "keeping its obj ids")
    bop.add_argument("models_dir", metavar="MODELS_DIR")
    bop.add_argument("--catalog", default="catalog", help=f"{where}; default ./catalog")
    _add_collision_options(bop)
    bop.set_defaults(func=_cmd_objects_import_bop)
    for name, func, helptext in (("list", _cmd_objects_list, "list the classes of a catalog"),
                                 ("show", _cmd_objects_show, "write a PNG of one class: 4 views, its stable poses")):
        cmd = osub.add_parser(name, help=helptext)
        if name == "show":
            cmd.add_argument("name", metavar="NAME")
            cmd.add_argument("--out", default="object.png")
        cmd.add_argument("--catalog", default="catalog", help=f"a catalog folder, or '{BUILTIN_CATALOG}' for "
                         "tablesim's own ten classes; default ./catalog")
        cmd.set_defaults(func=func)


def _record_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--record", default=None, metavar="RUN.mcap",
                        help="also record every frame as ROS 2 messages to this MCAP file (needs tablesim[ros])")
    parser.add_argument("--points", action="store_true", help="with --record: also a PointCloud2 per frame")


def _listed(kind: str) -> str:
    """The registered names of a stage kind for help texts: ``particle, gaussian``."""
    return ", ".join(stages.names(kind))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="tablesim", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    show = sub.add_parser("show", help="render one sample and write a contact sheet PNG")
    show.add_argument("--preset", default="thesis", help="preset name (scenes/presets) or YAML path")
    show.add_argument("--seed", type=int, default=0)
    show.add_argument("--index", type=int, default=0, help="sample index within the seed")
    show.add_argument("--num", type=int, default=None, help="exactly this many objects")
    show.add_argument("--samples", type=int, default=1, help="N > 1: the rgb of N samples (from --index) in a grid")
    show.add_argument("--width", type=int, default=None)
    show.add_argument("--height", type=int, default=None)
    show.add_argument("--fy", type=float, default=None, help="focal length in pixels (fx = fy)")
    show.add_argument("--camera", default=None, help=_CAMERA_HELP)
    show.add_argument("--out", default="preview.png")
    show.set_defaults(func=_cmd_show)

    gen = sub.add_parser("generate", help="generate a COCO + BOP dataset (deterministic, parallel, resumable)")
    gen.add_argument("--out", required=True, help="output folder (new or empty, or an interrupted run with --resume)")
    gen.add_argument("--num", type=int, default=100, help="number of samples (default: a 100-sample demo)")
    gen.add_argument("--preset", default="thesis")
    gen.add_argument("--seed", type=int, default=0)
    gen.add_argument("--workers", type=int, default=1)
    gen.add_argument("--split", default="train=0.85,val=0.15")
    gen.add_argument("--format", default="coco,bop", help="comma-separated: coco, bop")
    gen.add_argument("--noise", default="none", help="depth noise model: none, kinect, kinect_holes (stronger "
                     "holes: dark surfaces, edges), thesis, heavy")
    gen.add_argument("--keep-clean-depth", action="store_true", help="also store the noise-free depth")
    gen.add_argument("--polygons", action="store_true", help="COCO segmentation as polygons instead of RLE")
    gen.add_argument("--backend", default="process", help="process (this machine) or ray (a Ray cluster)")
    gen.add_argument("--ray-address", default=None, help="address of an existing Ray cluster (default: local)")
    gen.add_argument("--resume", action="store_true", help="continue an interrupted run in --out")
    gen.add_argument("--allow-other-versions", action="store_true",
                     help="with --resume: go on (warning) when the libraries or GL renderer differ from the run's")
    gen.add_argument("--shard-size", type=int, default=10, help="samples per work unit")
    gen.add_argument("--width", type=int, default=None)
    gen.add_argument("--height", type=int, default=None)
    gen.add_argument("--fy", type=float, default=None)
    gen.add_argument("--camera", default=None, help=_CAMERA_HELP)
    gen.add_argument("--quiet", action="store_true", help="no progress bar")
    gen.set_defaults(func=_cmd_generate)

    ev = sub.add_parser("evaluate", help="run perception stages on a dataset split and score them")
    where = ev.add_mutually_exclusive_group(required=True)
    where.add_argument("--data", help="a dataset written by tablesim generate")
    where.add_argument("--bop", help="a standard BOP dataset ROOT/NAME (BOP 19 layout, targets file, mm models): "
                       "scored with the gt or degraded segmenter and the pose stages; no tracking")
    ev.add_argument("--split", default=None, help="the split to score (default: val; with --poses, the results "
                    "file's)")
    ev.add_argument("--segmenter", default=None, choices=stages.names("segmenter"),
                    help="default gt; results: the masks of --results (another detector's COCO results), refined, "
                    "posed and tracked like a segmenter's")
    ev.add_argument("--checkpoint", default=None,
                    help="weights of the learned segmenter (a tablesim train checkpoint; default: the shipped one)")
    ev.add_argument("--refine", default=None, choices=stages.names("refiner"),
                    help="default none; don: Difference-of-Normals edge refinement; grabcut: colour GrabCut from "
                    "each mask's bands (the paper's Fig. 3 baseline)")
    ev.add_argument("--pose", default=None, help=f"comma-separated pose stages (default mask): {_listed('pose')}")
    ev.add_argument("--tracker", default=None, help="none (default) or comma-separated trackers "
                    f"({_listed('tracker')}): replay each image's scene and track its objects (initialised by "
                    "segmenter + refine + mesh pose)")
    ev.add_argument("--track-seconds", default="1,3", help="times (s) at which tracked poses are scored")
    ev.add_argument("--motion", default="static", help="tracking protocol: static (thesis: objects at rest) or "
                    "moving (objects slide and turn, an arm sweeps through the view)")
    ev.add_argument("--no-reinit", action="store_true", help="never re-detect and restart low-scoring tracks")
    ev.add_argument("--noise", default="none", help="test-time depth noise: none, kinect, kinect_holes, thesis, heavy")
    ev.add_argument("--augment", default="none", help="test-time RGB augmentation: none, flip, medium, heavy")
    ev.add_argument("--offset", default="0", help="mask-pose bias offsets in m, e.g. -0.01,0,0.02 (Table 4.4)")
    ev.add_argument("--seed", type=int, default=0)
    ev.add_argument("--limit", type=int, default=None, help="only the first N images")
    ev.add_argument("--workers", type=int, default=1)
    ev.add_argument("--skip-check", action="store_true", help="do not run tablesim check on the dataset first")
    ev.add_argument("--quiet", action="store_true")
    ev.add_argument("--results", default=None, help="a COCO results file (segm RLE or polygons, scores): alone, "
                    "its mask AP is scored and no stage runs; with --segmenter results its masks go through "
                    "--refine, --pose and --tracker")
    ev.add_argument("--score-threshold", type=float, default=0.0,
                    help="with --segmenter results: drop results scoring less")
    ev.add_argument("--poses", default=None, help="score this BOP 19 pose results file (METHOD_DATASET-SPLIT.csv, "
                    "any method's) with VSD, MSSD, MSPD and AR as the BOP toolkit does, instead of running stages")
    ev.add_argument("--no-vsd", action="store_true", help="with --poses: leave VSD out (no model rendering)")
    ev.add_argument("--overlays", type=int, default=0, help="draw the first N images (predicted masks, boxes, "
                    "classes, posed model outlines: truth green, estimate magenta) into OUT/overlays/ (0: none)")
    ev.add_argument("--out", required=True, help="report folder")
    _add_rerun_arguments(ev)
    ev.set_defaults(func=_cmd_evaluate)

    demo = sub.add_parser("env-demo", help="run a policy in tablesim/TableTop-v0 and write a GIF or MP4 "
                          "(head | overview)")
    demo.add_argument("--policy", choices=["random", "scripted"], default="scripted")
    demo.add_argument("--episodes", type=int, default=1)
    demo.add_argument("--out", default="demo.gif", help=".gif or .mp4 (MP4: tablesim[video])")
    demo.add_argument("--seed", type=int, default=0)
    demo.add_argument("--width", type=int, default=320)
    demo.add_argument("--height", type=int, default=240)
    demo.add_argument("--max-steps", type=int, default=100)
    demo.add_argument("--robot", default=None, help="baxter (primitives, the default) | baxter_mesh (robosuite's "
                      "meshes: pip install --no-deps robosuite==1.5.2)")
    _add_rerun_arguments(demo)
    _record_arguments(demo)
    demo.set_defaults(func=_cmd_env_demo)

    col = sub.add_parser("collect", help="record episodes of a policy (scripted grasps) to HDF5 for imitation "
                         "learning (robomimic layout; needs tablesim[record])")
    col.add_argument("--policy", choices=["random", "scripted"], default="scripted")
    col.add_argument("--episodes", type=int, default=10)
    col.add_argument("--out", default="demos.h5")
    col.add_argument("--seed", type=int, default=0, help="episode k is reset with seed + k")
    col.add_argument("--obs-mode", default="rgbd", help="rgbd, rgbd_seg, state or pointcloud")
    col.add_argument("--preset", default="thesis")
    col.add_argument("--width", type=int, default=160)
    col.add_argument("--height", type=int, default=120)
    col.add_argument("--max-steps", type=int, default=150)
    col.add_argument("--compression", choices=["gzip", "none"], default="gzip")
    col.set_defaults(func=_cmd_collect)

    rep = sub.add_parser("replay", help="replay a recorded HDF5 file: restore its states, step its actions, compare "
                         "states and frames bit for bit (exit 1 if any differ)")
    rep.add_argument("file", help="an HDF5 file written by tablesim collect or RecordEpisodes")
    rep.add_argument("--demo", default=None, help="comma-separated episodes (demo_0,demo_3; default: all)")
    rep.add_argument("--render", default=None, metavar="OUT.mp4|OUT.gif", help="write the re-rendered head camera")
    rep.add_argument("--allow-other-versions", action="store_true", help="replay a file recorded with another "
                     "tablesim or mujoco version (states may then differ)")
    rep.set_defaults(func=_cmd_replay)

    tele = sub.add_parser("teleop", help="drive an arm with the keyboard (ee_delta control): a MuJoCo viewer "
                          "window, or with no display a terminal UI beside a live PNG; --keys runs a script headless")
    tele.add_argument("--preset", default="thesis")
    tele.add_argument("--arm", default="left", help="the arm the keys drive first: left or right (tab switches)")
    tele.add_argument("--record", default=None, metavar="FILE.h5", help="record the session to HDF5 (the layout of "
                      "tablesim collect, one demo per reset; tablesim replay replays it; needs tablesim[record])")
    tele.add_argument("--image", default=None, metavar="PATH.png", help="write the head camera's image here after "
                      "every step (atomically)")
    tele.add_argument("--keys", default=None, help="a scripted key sequence, one step per key, run headless: e.g. "
                      "'wwww....<tab>ee<space>' (named keys: <tab>, <space>, <esc>; '.' holds)")
    tele.add_argument("--ui", default="auto", help="auto (the viewer with a display, else the terminal), viewer "
                      "or terminal")
    tele.add_argument("--seed", type=int, default=0, help="the first scene's seed (n: next seed)")
    tele.add_argument("--width", type=int, default=320)
    tele.add_argument("--height", type=int, default=240)
    tele.set_defaults(func=_cmd_teleop)

    td = sub.add_parser("track-demo", help="track a scene's objects and draw the tracked model outlines (GIF or MP4)")
    td.add_argument("--out", default="track.gif", help=".gif or .mp4 (MP4: tablesim[video])")
    td.add_argument("--tracker", default="particle,gaussian",
                    help=f"one or several comma-separated, side by side: {_listed('tracker')}")
    td.add_argument("--preset", default="thesis")
    td.add_argument("--seed", type=int, default=0)
    td.add_argument("--motion", default="moving", help="static or moving (objects slide, an arm sweeps)")
    td.add_argument("--seconds", type=float, default=3.0)
    td.add_argument("--hz", type=float, default=10.0)
    td.add_argument("--segmenter", default="gt", choices=[n for n in stages.names("segmenter") if n != "results"],
                    help="initial detections")
    td.add_argument("--width", type=int, default=640)
    td.add_argument("--height", type=int, default=480)
    _add_rerun_arguments(td)
    _record_arguments(td)
    td.set_defaults(func=_cmd_track_demo)

    ros = sub.add_parser("ros2", help="a ROS 2 node (needs rclpy): publish an env live, or run perception on "
                         "subscribed rgb/depth/camera_info and publish the estimated poses")
    mode = ros.add_mutually_exclusive_group(required=True)
    mode.add_argument("--publish", action="store_true", help="run a policy in the env and publish every step")
    mode.add_argument("--subscribe", action="store_true", help="run the pipeline on incoming image triples")
    ros.add_argument("--policy", choices=["random", "scripted"], default="scripted")
    ros.add_argument("--episodes", type=int, default=1)
    ros.add_argument("--seed", type=int, default=0)
    ros.add_argument("--width", type=int, default=320)
    ros.add_argument("--height", type=int, default=240)
    ros.add_argument("--max-steps", type=int, default=100)
    ros.add_argument("--fast", action="store_true", help="publish as fast as the env steps (not in real time)")
    ros.add_argument("--points", action="store_true", help="also publish PointCloud2")
    ros.add_argument("--segmenter", default="learned", choices=["learned"],
                     help="segmenter of --subscribe (the others read the ground truth, which a topic does not carry)")
    ros.add_argument("--tracker", default="particle", choices=["none", *stages.names("tracker")])
    ros.set_defaults(func=_cmd_ros2)

    from tablesim.learn.cli import add_train_arguments

    tr = sub.add_parser("train", help="train the learned RGB-D segmenter on a generated dataset")
    add_train_arguments(tr)
    tr.set_defaults(func=_cmd_train)

    check = sub.add_parser("check", help="validate a dataset; prints each problem with its file, exit 1 if any")
    check.add_argument("dir")
    check.add_argument("--max-problems", type=int, default=None, help="stop after this many problems")
    check.set_defaults(func=_cmd_check)

    ex = sub.add_parser("export", help="write a dataset in another tool's layout (yolo: Ultralytics segmentation; "
                        "mcap: ROS 2 messages)")
    ex.add_argument("format", choices=["yolo", "mcap"], help="yolo: images/, labels/ (polygons) and data.yaml; "
                    "mcap: one .mcap file of ROS 2 messages (images, camera info, tf, markers), needs tablesim[ros]")
    ex.add_argument("dir", help="a dataset written by tablesim generate (yolo: with its COCO files; mcap: BOP)")
    ex.add_argument("--out", required=True, help="yolo: output folder (new or empty); mcap: the .mcap file")
    ex.add_argument("--split", default=None, help="comma-separated splits (default: all)")
    ex.add_argument("--hz", type=float, default=1.0, help="mcap: images per second of stamp time (image k at k/hz)")
    ex.add_argument("--points", action="store_true", help="mcap: also a PointCloud2 per image")
    ex.set_defaults(func=_cmd_export)

    view = sub.add_parser("view", help="log a dataset (and an evaluation's estimates) to rerun: a viewer or an .rrd")
    view.add_argument("dir", help="a dataset written by tablesim generate")
    view.add_argument("--split", default=None, help="comma-separated splits (default: all, or the --report's)")
    view.add_argument("--limit", type=int, default=None, help="only the first N images of each split")
    view.add_argument("--report", default=None, help="a tablesim evaluate --out folder of this dataset: its "
                      "estimates and per-object errors too")
    _add_rerun_arguments(view)
    view.set_defaults(func=_cmd_view)
    _add_objects_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except TablesimError as exc:
        print(f"tablesim: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
