"""Scripted grasping from ground-truth poses against the same grasps from perceived poses (pick task).

    python tools/bench_perceived_grasp.py [--episodes 50] [--width 320 --height 240] [--max-steps 150] [--write]

Both runs use ``ScriptedGraspPolicy`` (``ee_delta``, task ``pick``) on seeds 0..N-1, so they see the same scenes
and targets:

1. ground truth: ``state`` obs, poses from ``info["objects"]`` (as in tools/bench_env.py);
2. perceived: ``rgbd`` obs inside ``PerceptionWrapper`` with ``Pipeline("gt", None, "mesh", "particle")``; the
   policy reads ``perceived_info(info, obs)`` (its poses replaced by the tracked ones, matched to the true
   instances by class + nearest). The policy plans its grasp from the first observation after ``reset``.

Prints both success rates, the perceived target's position error at the plan (m), per-episode seconds and the
pipeline's time per step; with ``--write`` replaces the section "Grasping with perceived poses" of
docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import collections
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

sys.path.insert(0, str(Path(__file__).resolve().parent))
import numpy as np  # noqa: E402

from tablesim.envs.perception_wrapper import PerceptionWrapper, perceived_info  # noqa: E402
from tablesim.envs.policies import ScriptedGraspPolicy  # noqa: E402
from tablesim.envs.tabletop import TableTopEnv  # noqa: E402
from tablesim.perception.pipeline import Pipeline  # noqa: E402

from bench_render import command_line, machine, publish  # noqa: E402

SECTION = "## Grasping with perceived poses"


def episode(env, policy, seed: int, max_steps: int, perceived: bool) -> dict:
    """One seeded episode; success, target label, the target's perceived position error at the plan (m; 0 for
    ground truth, inf when it was not perceived), seconds, mean pipeline seconds per step and re-initialisations."""
    t0 = time.perf_counter()
    obs, info = env.reset(seed=seed)
    policy.reset()
    objs = info["objects"]
    k = int(np.flatnonzero(objs["instance_id"] == info["target_instance"])[0])
    err, perception = 0.0, []
    if perceived:
        got = perceived_info(info, obs)["objects"]
        err = float(np.linalg.norm(got["T_world_obj"][k, :3, 3] - objs["T_world_obj"][k, :3, 3]))
        err = err if got["perceived"][k] else float("inf")
    steps, done = 0, False
    while not done and steps < max_steps:
        view = perceived_info(info, obs) if perceived else info
        obs, _, terminated, truncated, info = env.step(policy(obs, view))
        if perceived:
            perception.append(info["perception"]["timings"]["total"])
        steps, done = steps + 1, terminated or truncated
    reinit = info["perception"]["reinitialized_total"] if perceived else 0
    return {"success": bool(info.get("success", False)), "target": objs["label"][k], "error": err,
            "seconds": time.perf_counter() - t0, "perception": statistics.fmean(perception) if perception else 0.0,
            "reinit": reinit}


def run(perceived: bool, episodes: int, width: int, height: int, max_steps: int) -> list[dict]:
    mode = "rgbd" if perceived else "state"
    env = TableTopEnv(obs_mode=mode, control_mode="ee_delta", task="pick", width=width, height=height,
                      max_episode_steps=max_steps, visibility=False)
    if perceived:
        env = PerceptionWrapper(env, Pipeline("gt", None, "mesh", "particle", catalog=env.unwrapped.catalog))
    policy = ScriptedGraspPolicy(env.unwrapped.catalog)
    out = []
    try:
        for seed in range(episodes):
            out.append(episode(env, policy, seed, max_steps, perceived))
            r = out[-1]
            print(f"{'perceived' if perceived else 'truth':9s} seed {seed:3d} {r['target']:9s} "
                  f"{'ok  ' if r['success'] else 'FAIL'} err {1000 * r['error']:6.1f} mm {r['seconds']:6.2f} s",
                  flush=True)
    finally:
        env.close()
    return out


def row(name: str, results: list[dict]) -> str:
    n = len(results)
    wins = sum(r["success"] for r in results)
    per: dict[str, list[int]] = collections.defaultdict(lambda: [0, 0])
    for r in results:
        per[r["target"]][0] += r["success"]
        per[r["target"]][1] += 1
    classes = ", ".join(f"{k} {v[0]}/{v[1]}" for k, v in sorted(per.items()))
    errs = np.array([r["error"] for r in results])
    found = errs[np.isfinite(errs)]
    err = f"{1000 * np.median(found):.1f} / {1000 * found.max():.1f}" if len(found) and name != "truth" else "-"
    ms = f"{1000 * statistics.fmean(r['perception'] for r in results):.0f}" if name != "truth" else "-"
    reinit = f"{statistics.fmean(r['reinit'] for r in results):.1f}" if name != "truth" else "-"
    return (f"| {name} | {wins}/{n} ({wins / n:.0%}) | {classes} | {err} | "
            f"{statistics.fmean(r['seconds'] for r in results):.2f} | {ms} | {reinit} |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=240)
    ap.add_argument("--max-steps", type=int, default=150)
    ap.add_argument("--write", action="store_true", help="update docs/benchmarks.md")
    args = ap.parse_args(argv)
    truth = run(False, args.episodes, args.width, args.height, args.max_steps)
    seen = run(True, args.episodes, args.width, args.height, args.max_steps)
    same = all(a["target"] == b["target"] for a, b in zip(truth, seen))
    cmd = command_line(__file__, argv)
    text = "\n".join([
        f"{SECTION}\n",
        f"`{cmd.strip()}` — `ScriptedGraspPolicy` (`ee_delta`, task `pick`, at most {args.max_steps} steps) on "
        f"seeds 0..{args.episodes - 1}, from ground-truth poses (`state` obs) and from perceived ones (`rgbd` obs "
        f"{args.width}x{args.height} in `PerceptionWrapper` with `Pipeline(\"gt\", None, \"mesh\", \"particle\")`, "
        f"poses matched to the instances by class + nearest; same scenes and targets: {'yes' if same else 'NO'}), "
        f"on {machine()}.\n",
        "| poses | success | by target class | target error at plan, median / max mm | s / episode | "
        "pipeline ms / step | re-inits / episode |",
        "|---|---:|---|---:|---:|---:|---:|",
        row("truth", truth),
        row("perceived", seen),
        "",
    ])
    return publish(text, args.write)


if __name__ == "__main__":
    sys.exit(main())
