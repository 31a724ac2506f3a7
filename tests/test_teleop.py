"""Keyboard teleoperation (tablesim.envs.teleop): the key table moves the chosen grip site in the commanded
direction by the commanded step, turns it, closes its gripper, switches arms and resets; a recorded session
replays bit for bit; the CLI's scripted mode writes the live image and the HDF5 file; the terminal reader
hands keys over and restores the terminal."""

from __future__ import annotations

import contextlib
import io
import os
import pty
import termios
import threading

import numpy as np
import pytest

from tablesim import cli
from tablesim.envs.controllers import EE_POS_STEP, EE_YAW_STEP, GRIPPER_OPEN
from tablesim.envs.record import EpisodeFile, RecordEpisodes, get_state, replay
from tablesim.envs.tabletop import TableTopEnv
from tablesim.envs.teleop import (
    DEFAULT_SCALE,
    KEYS,
    Teleop,
    decode_terminal,
    grip_yaw,
    make_teleop_env,
    parse_keys,
    run_terminal,
    run_viewer,
    status_line,
    terminal_ticks,
    viewer_key,
)
from tablesim.errors import ConfigError
from tablesim.io import read_png

W, H = 64, 48
STEP = DEFAULT_SCALE * EE_POS_STEP  # m per key press
YAW = DEFAULT_SCALE * EE_YAW_STEP  # rad per key press
SETTLE = "....."  # holds: the arm reaches the commanded pose (position actuators lag about two steps)
POS_TOL = 0.15 * STEP  # m: the grip site ends within this of the commanded position (IK + actuator tracking)
STILL = 1e-3  # m: an arm that was not commanded moves less than this


@pytest.fixture(scope="module")
def env():
    e = make_teleop_env(width=W, height=H)
    yield e
    e.close()


def _grip(state, side: int) -> np.ndarray:
    return state.info["T_world_grip"][side]


def _run(teleop, keys: str):
    return teleop.run(parse_keys(keys))["last"]


def test_each_move_key_moves_the_grip_site_one_step_along_its_axis(env):
    teleop = Teleop(env, arm="left", seed=0)
    start = teleop.reset()
    p0 = _grip(start, 0)[:3, 3]
    expected = p0.copy()
    for keys, axis, sign in (("w" * 10, 0, +1), ("a" * 4, 1, +1), ("e" * 4, 2, -1)):
        state = _run(teleop, keys + SETTLE)
        expected[axis] += sign * STEP * len(keys)
        p = _grip(state, 0)[:3, 3]
        assert np.abs(p - expected).max() < POS_TOL, (keys, p - p0, expected - p0)
    assert np.allclose(_grip(state, 1), _grip(start, 1), atol=STILL)  # the right arm stayed put


def test_yaw_keys_turn_the_grip_site_about_world_z_and_back(env):
    teleop = Teleop(env, arm="left", seed=0)
    T0 = _grip(teleop.reset(), 0)
    T1 = _grip(_run(teleop, "zzzz" + SETTLE), 0)
    turned = (grip_yaw(T1) - grip_yaw(T0) + np.pi) % (2 * np.pi) - np.pi
    assert turned == pytest.approx(4 * YAW, abs=0.1 * YAW)
    assert abs(T1[2, 2] - T0[2, 2]) < 1e-3  # still pointing down: a turn about z only
    T2 = _grip(_run(teleop, "xxxx" + SETTLE), 0)
    back = (grip_yaw(T2) - grip_yaw(T0) + np.pi) % (2 * np.pi) - np.pi
    assert abs(back) < 0.1 * YAW


def test_gripper_keys_close_and_open_the_chosen_arms_fingers_only(env):
    teleop = Teleop(env, arm="left", seed=0)
    start = teleop.reset()
    assert start.obs["joints"][-2:] == pytest.approx([GRIPPER_OPEN, GRIPPER_OPEN], abs=1e-4)
    closed = _run(teleop, "<space>.....")
    assert closed.obs["joints"][-2] < 0.1 * GRIPPER_OPEN  # left fingers closed (nothing between them)
    assert closed.obs["joints"][-1] == pytest.approx(GRIPPER_OPEN, abs=1e-4)  # right still open
    assert "grip closed" in status_line(closed)
    opened = _run(teleop, "o.....")
    assert opened.obs["joints"][-2] > 0.9 * GRIPPER_OPEN


def test_tab_switches_the_arm_and_only_the_other_arm_moves(env):
    teleop = Teleop(env, arm="left", seed=0)
    start = teleop.reset()
    state = _run(teleop, "<tab>dddddd" + SETTLE)
    assert state.arm == "right"
    dy = _grip(state, 1)[:3, 3] - _grip(start, 1)[:3, 3]
    assert np.abs(dy - [0.0, -6 * STEP, 0.0]).max() < POS_TOL
    assert np.allclose(_grip(state, 0), _grip(start, 0), atol=STILL)


def test_reset_restores_the_initial_state_and_new_draws_another_scene(env):
    teleop = Teleop(env, arm="right", seed=5)
    teleop.reset()
    scene = env.scene
    initial = get_state(scene.model, scene.data)
    state = _run(teleop, "wwq<space><tab>+aa..r")
    assert state.event == "reset" and state.steps == 0 and state.seed == 5
    assert env.scene is not scene  # composed again from the same seed ...
    assert np.array_equal(get_state(env.scene.model, env.scene.data), initial)  # ... to the same state
    assert state.gripper == (1.0, 1.0) and state.arm == "left" and state.scale == 2 * DEFAULT_SCALE  # kept settings
    state = _run(teleop, "n")
    assert state.event == "new" and state.seed == 6
    assert not np.array_equal(env.scene.model.body_pos, scene.model.body_pos)


def test_one_tick_sums_its_move_keys_clipped_to_a_full_step_and_step_size_keys_scale_them(env):
    teleop = Teleop(env, arm="right", seed=0)
    teleop.reset()
    a = teleop.action(["w", "a", "q", "z"])
    assert a[5:9] == pytest.approx([DEFAULT_SCALE] * 4) and not a[:4].any()  # right arm's slice only
    assert a[[4, 9]] == pytest.approx([1.0, 1.0])  # grippers latched open
    assert teleop.action(["w"] * 5)[5] == 1.0  # one full controller step at most
    assert teleop.action(["w", "s"])[5] == 0.0
    for key, scale in (("+", 1.0), ("+", 1.0), ("-", 0.5), ("-", 0.25), ("-", 0.125), ("-", 0.125)):
        teleop.command(key)
        assert teleop.scale == scale
    assert teleop.action(["x"])[8] == -0.125


def test_a_recorded_session_replays_bit_for_bit(tmp_path):
    path = tmp_path / "teleop.h5"
    rec = RecordEpisodes(make_teleop_env(width=W, height=H), path)
    teleop = Teleop(rec, arm="left", seed=2)
    summary = teleop.run(parse_keys("wwee<space>..r<tab>aaz.<esc>q"))  # q after esc is never read
    rec.close()
    assert summary["quit"] and summary["episodes"] == 2 and summary["steps"] == 12
    with EpisodeFile(path) as f:
        assert f.demos == ["demo_0", "demo_1"]
        lengths = [len(f.episode(n)) for n in f.demos]
        assert lengths == [7, 5]
        assert f.config["control_mode"] == "ee_delta"
    result = replay(path)
    for name, r in result["demos"].items():
        assert r["states_equal"] and r["frames_equal"], (name, r)


def test_cli_keys_writes_the_image_and_the_h5_file(tmp_path, capsys):
    image, h5 = tmp_path / "live.png", tmp_path / "session.h5"
    rc = cli.main(["teleop", "--keys", "wwaa<tab>dd<space>..", "--width", str(W), "--height", str(H),
                   "--image", str(image), "--record", str(h5), "--arm", "left", "--seed", "3"])
    out = capsys.readouterr().out
    assert rc == 0 and "10 steps in 1 episodes" in out
    rgb = read_png(image, "rgb")
    assert rgb.shape == (H, W, 3) and rgb.std() > 10  # the head camera's view, not a blank image
    with EpisodeFile(h5) as f:
        ep = f.episode("demo_0")
        assert len(ep) == 10 and ep.seed == 3
    assert out.startswith("right x ")  # the last state line names the arm tab switched to


@pytest.mark.parametrize("argv, message", [
    (["teleop"], "expected an interactive terminal on stdin"),
    (["teleop", "--keys", "ww<f1>"], "unknown key 'f1' at position 2"),
    (["teleop", "--keys", "wwk"], "unknown key 'k'"),
    (["teleop", "--keys", "w", "--arm", "middle"], "unknown arm 'middle'; expected one of: left, right"),
    (["teleop", "--keys", "w", "--image", "live.jpg"], "expected a .png path"),
    (["teleop", "--keys", "w", "--ui", "window"], "unknown ui 'window'"),
])
def test_cli_bad_input_is_a_clear_error_before_any_env_is_built(argv, message, capsys, monkeypatch):
    monkeypatch.setattr("sys.stdin", io.StringIO(""))  # not a tty
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert cli.main(argv) == 2
    assert message in capsys.readouterr().err


def test_teleop_refuses_an_env_without_ee_delta_control():
    with pytest.raises(ConfigError, match="expected a TableTopEnv with control_mode 'ee_delta'.*'joint_delta'"):
        Teleop(TableTopEnv(width=W, height=H, control_mode="joint_delta"))


def test_key_sequences_terminal_bytes_and_viewer_codes_name_the_same_keys():
    assert parse_keys("wa <tab><space>.<esc>") == ["w", "a", "space", "tab", "space", ".", "esc"]
    assert decode_terminal("wA \t\x1b[A.k\x1b") == ["w", "a", "space", "tab", ".", "esc"]  # arrow dropped
    assert decode_terminal("\x03") == ["esc"]
    assert [viewer_key(c) for c in (87, 65, 32, 258, 256, 61, 45, 75)] == ["w", "a", "space", "tab", "esc", "=",
                                                                          "-", None]
    moves = [(k.axis, k.sign) for k in KEYS.values() if k.command == "move"]
    assert sorted(moves) == [(a, s) for a in range(4) for s in (-1.0, 1.0)]  # each axis both ways, once


def test_terminal_reader_hands_over_keys_per_tick_and_restores_the_terminal():
    master, slave = pty.openpty()
    try:
        with os.fdopen(slave, "r", closefd=False) as stream:
            before = termios.tcgetattr(slave)
            ticks = terminal_ticks(0.05, stream)
            assert next(ticks) == []  # no key in the first period
            os.write(master, b"wa")
            first = next(ticks)
            assert not termios.tcgetattr(slave)[3] & termios.ICANON  # cbreak while reading
            os.write(master, b"\t\x1b")
            second = next(ticks)
            third = next(ticks)
            ticks.close()
            assert termios.tcgetattr(slave) == before
        assert (first, second, third) == (["w", "a"], ["tab", "esc"], [])
    finally:
        os.close(master)
        os.close(slave)


def test_terminal_ui_steps_until_esc_writes_the_live_image_and_restores_the_terminal(env, tmp_path):
    image, out = tmp_path / "live.png", io.StringIO()
    master, slave = pty.openpty()
    done = threading.Event()

    def typist():  # 'w', a character that is no key, esc; again until the UI has quit
        while not done.wait(0.3):
            os.write(master, b"w<\x1b")

    thread = threading.Thread(target=typist, daemon=True)
    try:
        with os.fdopen(slave, "r", closefd=False) as stream:
            before = termios.tcgetattr(slave)
            thread.start()
            summary = run_terminal(Teleop(env, seed=0), image, out=out, stream=stream)
            assert termios.tcgetattr(slave) == before
    finally:
        done.set()
        thread.join()
        os.close(master)
        os.close(slave)
    assert summary["quit"]  # esc ended it (on the first tick its keys reached, maybe the first of all)
    assert read_png(image, "rgb").shape == (H, W, 3)
    lines = out.getvalue().split("\r\x1b[K")
    assert lines[0].startswith("keys: w grip site +x") and lines[-1].startswith("left  x +0.5")


class FakeViewer:
    """``mujoco.viewer.launch_passive`` without a window: each ``sync`` presses the next scripted GLFW key codes
    through the key callback; the window "closes" when the script runs out."""

    def __init__(self, script, opened):
        self.script, self.opened = script, opened

    def __call__(self, model, data, *, key_callback, show_left_ui=True):
        self.opened.append(model)
        self.key_callback, self.running = key_callback, True
        return self

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def is_running(self):
        return self.running

    def lock(self):
        return contextlib.nullcontext()

    def sync(self):
        if not self.script:
            self.running = False
            return
        for code in self.script.pop(0):
            self.key_callback(code)


def test_viewer_ui_reads_its_key_callback_and_reopens_the_window_on_a_new_scene(env, monkeypatch):
    import mujoco.viewer

    opened, out = [], io.StringIO()
    w, r, tab, esc = 87, 82, 258, 256
    monkeypatch.setattr(mujoco.viewer, "launch_passive", FakeViewer([[w, w], [r], [tab], [esc]], opened))
    teleop = Teleop(env, seed=0)
    p0 = _grip(teleop.reset(), 0)[:3, 3]
    summary = run_viewer(teleop, out=out)
    assert summary["quit"] and teleop.arm == "right"
    assert len(opened) == 2 and opened[1] is env.scene.model and opened[0] is not opened[1]  # reopened after r
    assert summary["steps"] == 4  # hold, w+w (one tick); after the reset: hold, tab; esc steps no more
    assert summary["episodes"] == 2
    assert "left  x +0.5" in out.getvalue() and "right x +0.5" in out.getvalue()
    assert np.allclose(_grip(summary["last"], 0)[:3, 3], p0, atol=STILL)  # reset undid the w step


def test_terminal_reader_refuses_a_stream_that_is_not_a_terminal():
    with pytest.raises(ConfigError, match="expected an interactive terminal on stdin"):
        next(terminal_ticks(0.05, io.StringIO("")))
