"""Keyboard teleoperation of ``TableTopEnv`` on the ``ee_delta`` controller (the thesis' ``UserInterface``).

``KEYS`` is the whole key -> action mapping, a plain table (world frame: x away from the robot, y to its left,
z up; yaw about world z, counter-clockwise seen from above):

    w / s   grip site +x / -x        a / d   +y / -y        q / e   +z (up) / -z (down)
    z / x   yaw + / -                space   gripper open <-> closed    o / c   gripper open / closed
    tab     switch arm (left <-> right)      + (or =) / -   step size x2 / x0.5
    r       reset (the same scene again)     n              new scene (next seed)
    .       hold (one step, no motion)       esc            quit

``Teleop`` turns keys into env steps. One *tick* is one ``env.step``: the motion keys of the tick add up (per
axis, clipped to one full controller step, ``EE_POS_STEP`` m / ``EE_YAW_STEP`` rad) on the chosen arm; the other
arm holds still; each arm's gripper action is its latched open/closed state (the ``ee_delta`` gripper entry is
absolute). Step size: ``DEFAULT_SCALE`` (half a controller step: 1 cm, 4.3 deg per key), changed by ``+`` / ``-``
among ``STEP_SCALES``. A tick with no key (or ``.``) holds, so physics settles; ``r`` / ``n`` reset instead of
stepping (keeping arm and step size), ``esc`` ends the run; an episode the task ends (``pick``: success) goes on
in the next scene. Keys come from any iterable (``Teleop.run``): a scripted string (``parse_keys``), the
terminal (``terminal_ticks``) or the MuJoCo viewer's key callback (``run_viewer``). With ``RecordEpisodes``
around the env, every reset starts a new ``demo_K`` in the HDF5 file (the layout of ``tablesim collect``, so
``tablesim replay`` replays a session bit for bit).

    env = make_teleop_env(width=160, height=120)
    teleop = Teleop(env, arm="left", seed=0)
    summary = teleop.run(parse_keys("wwwww.....<tab>ee"))
"""

from __future__ import annotations

import os
import queue
import select
import shutil
import sys
import termios
import time
import tty
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tablesim.envs.controllers import EE_POS_STEP, SIDES
from tablesim.envs.tabletop import TableTopEnv
from tablesim.errors import ConfigError, unknown
from tablesim.io import write_png

ACTION_PER_ARM = 5  # ee_delta: [dx, dy, dz, dyaw, gripper] per arm, left arm first
STEP_SCALES = (0.125, 0.25, 0.5, 1.0)  # step size levels: fractions of one full ee_delta step
DEFAULT_SCALE = 0.5  # 1 cm and 0.075 rad per key press
OPEN, CLOSED = 1.0, -1.0  # ee_delta gripper actions


@dataclass(frozen=True)
class Key:
    """One row of the key table: ``command`` is ``move`` (``axis`` 0..3 = x, y, z, yaw; ``sign`` +-1),
    ``gripper`` (``sign`` +1 open, -1 close, 0 toggle), ``arm``, ``scale`` (``sign`` +1 bigger, -1 smaller),
    ``reset``, ``new``, ``hold`` or ``quit``."""

    key: str
    command: str
    help: str
    axis: int = -1
    sign: float = 0.0


KEYS: dict[str, Key] = {k.key: k for k in (
    Key("w", "move", "grip site +x (away from the robot)", 0, +1.0),
    Key("s", "move", "grip site -x (towards the robot)", 0, -1.0),
    Key("a", "move", "grip site +y (to the robot's left)", 1, +1.0),
    Key("d", "move", "grip site -y (to the robot's right)", 1, -1.0),
    Key("q", "move", "grip site +z (up)", 2, +1.0),
    Key("e", "move", "grip site -z (down)", 2, -1.0),
    Key("z", "move", "yaw + (counter-clockwise seen from above)", 3, +1.0),
    Key("x", "move", "yaw - (clockwise seen from above)", 3, -1.0),
    Key("space", "gripper", "gripper: toggle open / closed", sign=0.0),
    Key("o", "gripper", "gripper: open", sign=OPEN),
    Key("c", "gripper", "gripper: close", sign=CLOSED),
    Key("tab", "arm", "switch arm (left <-> right)"),
    Key("+", "scale", "step size x2 (at most one full controller step)", sign=+1.0),
    Key("=", "scale", "step size x2 (+ without shift)", sign=+1.0),
    Key("-", "scale", "step size x0.5", sign=-1.0),
    Key("r", "reset", "reset: the same scene again (same seed)"),
    Key("n", "new", "new scene (next seed)"),
    Key(".", "hold", "hold: one step without motion"),
    Key("esc", "quit", "quit"),
)}

#: Characters of a key sequence (``parse_keys``, the terminal) that name keys without a printable character.
CHAR_NAMES = {" ": "space", "\t": "tab", "\x1b": "esc"}


def key_table_markdown() -> str:
    """The key table as a markdown table (what the README shows)."""
    rows = ["| key | action |", "|---|---|"]
    rows += [f"| `{k.key}` | {k.help} |" for k in KEYS.values()]
    return "\n".join(rows)


def parse_keys(text: str) -> list[str]:
    """Key names of a scripted sequence, one tick each: single characters (``w``, ``.``, a space) and names in
    angle brackets (``<tab>``, ``<space>``, ``<esc>``). ConfigError for a key not in ``KEYS``."""
    out, i = [], 0
    while i < len(text):
        at = i
        if text[i] == "<" and ">" in text[i + 1:]:
            j = text.index(">", i + 1)
            name, i = text[i + 1:j], j + 1
        else:
            name, i = CHAR_NAMES.get(text[i], text[i]), i + 1
        if name not in KEYS:
            raise ConfigError(f"unknown key {name!r} at position {at} of the key sequence {text!r}; expected "
                              f"one of: {' '.join(KEYS)} (named keys in angle brackets: <tab>, <space>, <esc>)")
        out.append(name)
    return out


# ----------------------------------------------------------------------------------------------- the loop
def make_teleop_env(preset: str = "thesis", width: int = 320, height: int = 240, **kwargs) -> TableTopEnv:
    """The env teleoperation drives: ``ee_delta`` control, ``rgbd`` observations, the ``pick`` task (its reward
    and success in the state line), no visibility passes, no time limit; ``kwargs`` override."""
    config = {"preset": preset, "obs_mode": "rgbd", "control_mode": "ee_delta", "task": "pick", "width": width,
              "height": height, "visibility": False, "max_episode_steps": None, **kwargs}
    return TableTopEnv(**config)


@dataclass
class TeleopState:
    """What the operator sees: the tick's env output and the teleop settings."""

    obs: dict
    info: dict
    reward: float
    arm: str
    scale: float
    gripper: tuple[float, float]
    seed: int
    steps: int  # env steps in this episode
    event: str  # "" | "reset" | "new" | "success" | "quit"


class Teleop:
    """Keys -> ``ee_delta`` actions -> env steps, for the arm ``arm`` (``left`` | ``right``; ``tab`` switches).

    ``env``: a ``TableTopEnv`` with ``control_mode="ee_delta"`` or a wrapper of one (``RecordEpisodes`` records
    the session); ``seed``: the first episode's reset seed (``n`` goes to seed + 1, ...); ``scale``: the step
    size as a fraction of one full controller step (one of ``STEP_SCALES``). ``reset()`` must come first
    (``run`` calls it when it has not)."""

    def __init__(self, env, arm: str = "left", seed: int = 0, scale: float = DEFAULT_SCALE):
        base = env.unwrapped
        if getattr(getattr(base, "controller", None), "name", None) != "ee_delta":
            found = getattr(getattr(base, "controller", None), "name", type(base).__name__)
            raise ConfigError(f"expected a TableTopEnv with control_mode 'ee_delta' to teleoperate, found {found!r}")
        if arm not in SIDES:
            raise unknown("arm", arm, SIDES)
        if scale not in STEP_SCALES:
            raise ConfigError(f"expected a step scale among {STEP_SCALES}, found {scale!r}")
        self.env, self.arm, self.scale, self.seed = env, arm, float(scale), int(seed)
        self.gripper = [OPEN, OPEN]
        self.state: TeleopState | None = None
        self.resets = 0  # env resets so far (episodes begun)
        self.steps = 0  # env steps so far, all episodes

    # ---------------------------------------------------------------- commands
    def reset(self, seed: int | None = None, event: str = "reset") -> TeleopState:
        """Reset the env from ``seed`` (None: the current one), grippers open."""
        self.seed = self.seed if seed is None else int(seed)
        obs, info = self.env.reset(seed=self.seed)
        self.gripper = [OPEN, OPEN]
        self.resets += 1
        self.state = TeleopState(obs, info, 0.0, self.arm, self.scale, tuple(self.gripper), self.seed, 0, event)
        return self.state

    def action(self, keys) -> np.ndarray:
        """The (10,) ``ee_delta`` action of one tick's motion keys at the current arm, scale and grippers
        (applies no command: ``tick`` does)."""
        a = np.zeros(2 * ACTION_PER_ARM)
        k = SIDES.index(self.arm) * ACTION_PER_ARM
        for name in keys:
            row = KEYS[name]
            if row.command == "move":
                a[k + row.axis] += row.sign * self.scale
        a[k:k + 4] = np.clip(a[k:k + 4], -1.0, 1.0)
        a[ACTION_PER_ARM - 1::ACTION_PER_ARM] = self.gripper
        return a

    def tick(self, keys=()) -> TeleopState:
        """One tick: apply the keys' commands in order, then step the env once with the summed motion (or reset
        for ``r`` / ``n``). ``keys``: key names (``KEYS``) or one name; an empty tick holds."""
        keys = [keys] if isinstance(keys, str) else list(keys)
        bad = [k for k in keys if k not in KEYS]
        if bad:
            raise unknown("key", bad[0], KEYS)
        if self.state is None:
            self.reset()
        for name in keys:
            cmd = KEYS[name].command
            if cmd == "quit":
                self.state.event = "quit"
                return self.state
            if cmd in ("reset", "new"):
                return self.reset(self.seed + (cmd == "new"), cmd)
            self.command(name)
        obs, reward, terminated, truncated, info = self.env.step(self.action(keys))
        self.steps += 1
        s = self.state
        event = "success" if info.get("success") else ""
        self.state = TeleopState(obs, info, float(reward), self.arm, self.scale, tuple(self.gripper), self.seed,
                                 s.steps + 1, event)
        if terminated or truncated:  # a finished episode (pick: success) goes on in the next scene
            self.reset(self.seed + 1, "success" if terminated else "new")
        return self.state

    def command(self, name: str) -> None:
        """Apply a ``gripper``, ``arm`` or ``scale`` key (``tick`` does, in key order); other keys do nothing here."""
        row = KEYS[name]
        k = SIDES.index(self.arm)
        if row.command == "gripper":
            self.gripper[k] = -self.gripper[k] if row.sign == 0 else row.sign
        elif row.command == "arm":
            self.arm = SIDES[1 - k]
        elif row.command == "scale":
            i = STEP_SCALES.index(self.scale) + int(row.sign)
            self.scale = STEP_SCALES[int(np.clip(i, 0, len(STEP_SCALES) - 1))]

    def run(self, ticks, on_tick=None) -> dict:
        """Run ticks from an iterable (each item: a key name, a list of them, or None / () to hold) until it
        ends or ``esc``; ``on_tick(state)`` sees every tick's state (the first reset's too).

        Returns ``{"ticks", "steps" (env steps), "episodes" (resets), "quit" (bool), "last": TeleopState}``."""
        if self.state is None:
            self.reset()
        if on_tick is not None:
            on_tick(self.state)
        n, steps0, quit_ = 0, self.steps, False
        for item in ticks:
            state = self.tick(() if item is None else item)
            n += 1
            if state.event == "quit":
                quit_ = True
                break
            if on_tick is not None:
                on_tick(state)
        return {"ticks": n, "steps": self.steps - steps0, "episodes": self.resets, "quit": quit_, "last": self.state}


# ----------------------------------------------------------------------------------------------- display
def grip_yaw(T_world_grip: np.ndarray) -> float:
    """Yaw (rad, about world z) of a grip-site pose (4, 4): the direction of its x axis (the closing axis)."""
    return float(np.arctan2(T_world_grip[1, 0], T_world_grip[0, 0]))


def status_line(state: TeleopState) -> str:
    """One line: arm, grip-site position (m) and yaw (deg), gripper command and finger opening (mm), step size,
    seed, steps, reward."""
    k = SIDES.index(state.arm)
    T = state.info["T_world_grip"][k]
    x, y, z = T[:3, 3]
    opening = float(state.obs["joints"][-2 + k])
    grip = "open" if state.gripper[k] > 0 else "closed"
    event = f"  [{state.event}]" if state.event else ""
    return (f"{state.arm:5s} x {x:+.3f} y {y:+.3f} z {z:.3f} m yaw {np.degrees(grip_yaw(T)):+6.1f} deg | "
            f"grip {grip} {1000 * opening:4.1f} mm | step {100 * state.scale * EE_POS_STEP:.2f} cm | "
            f"seed {state.seed} t {state.steps} r {state.reward:+.3f}{event}")


def image_writer(path: str | Path | None):
    """An ``on_tick`` that writes the head camera's rgb to ``path`` (PNG, atomically: a viewer never reads half
    a file); None for no path."""
    if path is None:
        return None
    path = Path(path)
    if path.suffix.lower() != ".png":
        raise ConfigError(f"expected a .png path for the live image, found {str(path)!r}")

    def write(state: TeleopState) -> None:
        write_png(path, state.obs["rgb"])

    return write


def chain(*callbacks):
    """One ``on_tick`` calling each given one (None entries skipped)."""
    calls = [c for c in callbacks if c is not None]

    def call(state):
        for c in calls:
            c(state)

    return call


# ----------------------------------------------------------------------------------------------- terminal
def decode_terminal(data: str) -> list[str]:
    """Key names in characters read from a terminal in cbreak mode: a lone ESC is ``esc`` (an escape sequence,
    e.g. an arrow key, ``\\x1b[A``, is dropped), Ctrl-C / Ctrl-D quit, upper case counts as lower case,
    characters outside ``KEYS`` are ignored."""
    keys, i = [], 0
    while i < len(data):
        ch = data[i]
        if ch == "\x1b" and i + 1 < len(data) and data[i + 1] in "[O":
            i += 2
            while i < len(data) and not data[i].isalpha() and data[i] != "~":
                i += 1
            i += 1
            continue
        name = "esc" if ch in ("\x03", "\x04") else CHAR_NAMES.get(ch, ch.lower())
        if name in KEYS:
            keys.append(name)
        i += 1
    return keys


def terminal_ticks(period: float, stream=None, out=None):
    """Ticks (lists of key names) read from the terminal ``stream`` (default stdin) every ``period`` s, in
    cbreak mode (no echo, no line buffering; Ctrl-C still interrupts), the terminal restored when the
    generator ends. ConfigError when ``stream`` is not a terminal."""
    stream = sys.stdin if stream is None else stream
    if not stream.isatty():
        raise ConfigError("expected an interactive terminal on stdin for the keyboard, found none (stdin is not a "
                          "tty): run in a terminal, or give a scripted sequence with --keys")
    fd = stream.fileno()
    saved = termios.tcgetattr(fd)
    try:
        tty.setcbreak(fd, termios.TCSANOW)  # keeps keys typed while the scene was loading
        deadline = time.monotonic()
        while True:
            deadline += period
            keys = []
            while True:  # poll at least once, even when the last step overran the period
                ready, _, _ = select.select([fd], [], [], max(0.0, deadline - time.monotonic()))
                if not ready:
                    break
                keys += decode_terminal(os.read(fd, 64).decode(errors="ignore"))
            deadline = max(deadline, time.monotonic())  # a slow step does not make the next ticks rush
            yield keys
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, saved)
        if out is not None:
            out.write("\n")
            out.flush()


def run_terminal(teleop: Teleop, image: str | Path | None = None, out=None, stream=None) -> dict:
    """The terminal UI: keys from the terminal at the env's control rate, the state line rewritten in place on
    ``out`` (default stdout), the live head-camera image written to ``image`` every tick."""
    out = sys.stdout if out is None else out

    def show(state):
        width = shutil.get_terminal_size().columns
        out.write("\r\x1b[K" + status_line(state)[: width - 1])  # one line, rewritten in place
        out.flush()

    out.write(help_text() + "\n")
    ticks = terminal_ticks(teleop.env.unwrapped.control_dt, stream, out)
    try:
        return teleop.run(ticks, chain(image_writer(image), show))
    finally:
        ticks.close()  # restores the terminal


def help_text() -> str:
    return "keys: " + ", ".join(f"{k.key} {k.help.split(' (')[0]}" for k in KEYS.values() if k.key != "=")


# ----------------------------------------------------------------------------------------------- viewer
#: GLFW key codes of the MuJoCo viewer's key callback -> key names (letters: their upper-case ASCII codes).
GLFW_KEYS = {32: "space", 258: "tab", 256: "esc", 61: "=", 45: "-", 334: "+", 333: "-", 46: "."}


def viewer_key(code: int) -> str | None:
    """The key name of a GLFW key code (``mujoco.viewer``'s ``key_callback``), None for keys not in ``KEYS``."""
    if 65 <= code <= 90 and chr(code).lower() in KEYS:
        return chr(code).lower()
    return GLFW_KEYS.get(code)


def display_available() -> bool:
    """A display to open a window on (``DISPLAY`` / ``WAYLAND_DISPLAY``) and ``mujoco.viewer`` importable."""
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return False
    try:
        import mujoco.viewer  # noqa: F401
    except ImportError:
        return False
    return True


def run_viewer(teleop: Teleop, image: str | Path | None = None, out=None) -> dict:
    """The MuJoCo passive viewer: keys from its key callback, one tick per control period, the state line on
    ``out``, the head camera to ``image`` when given. The viewer keeps its own shortcuts, which may act too
    (``tab`` hides its left panel, some letters toggle render flags; tested with a stand-in viewer only, no
    display here). A reset composes a new scene (a new model), so the window is reopened on it."""
    import mujoco.viewer

    out = sys.stdout if out is None else out
    keys: queue.Queue = queue.Queue()
    period = teleop.env.unwrapped.control_dt
    out.write(help_text() + "\n")
    if teleop.state is None:
        teleop.reset()
    summary = {"ticks": 0, "steps": 0, "episodes": teleop.resets, "quit": False, "last": teleop.state}
    write_image = image_writer(image)
    while not summary["quit"]:
        scene = teleop.env.unwrapped.scene
        with mujoco.viewer.launch_passive(scene.model, scene.data, key_callback=lambda c: keys.put(viewer_key(c)),
                                          show_left_ui=False) as viewer:
            while viewer.is_running():
                t0 = time.monotonic()
                pending = []
                while not keys.empty():
                    k = keys.get_nowait()
                    pending += [k] if k is not None else []
                with viewer.lock():
                    state = teleop.tick(pending)
                summary.update(ticks=summary["ticks"] + 1, last=state, episodes=teleop.resets, steps=teleop.steps)
                if state.event == "quit":
                    summary["quit"] = True
                    break
                if write_image is not None:
                    write_image(state)
                out.write("\r\x1b[K" + status_line(state))
                out.flush()
                if teleop.env.unwrapped.scene is not scene:
                    break  # a new scene: reopen the window on its model
                viewer.sync()
                time.sleep(max(0.0, period - (time.monotonic() - t0)))
            else:
                summary["quit"] = True  # the window was closed
    out.write("\n")
    return summary


# ----------------------------------------------------------------------------------------------- entry point
UIS = ("auto", "viewer", "terminal")


def run_teleop(preset: str = "thesis", arm: str = "left", record: str | Path | None = None,
               image: str | Path | None = None, keys: str | None = None, seed: int = 0, width: int = 320,
               height: int = 240, ui: str = "auto", out=None) -> dict:
    """``tablesim teleop``: with ``keys`` run that scripted sequence headless (``parse_keys``) and return; else
    open the viewer (``ui`` ``auto`` with a display, or ``viewer``) or the terminal UI. ``record``: an HDF5
    file (``RecordEpisodes``, one ``demo_K`` per reset); ``image``: the live head-camera PNG.

    Returns ``Teleop.run``'s summary plus ``"record"``, ``"image"`` (paths or None) and ``"ui"`` (``keys`` |
    ``viewer`` | ``terminal``)."""
    if ui not in UIS:
        raise unknown("ui", ui, UIS)
    if arm not in SIDES:
        raise unknown("arm", arm, SIDES)
    ticks = parse_keys(keys) if keys is not None else None
    mode = "keys" if ticks is not None else ("viewer" if ui == "viewer" or (ui == "auto" and display_available())
                                             else "terminal")
    if mode == "terminal" and not sys.stdin.isatty():
        raise ConfigError("expected an interactive terminal on stdin (or a display for the viewer) to read keys, "
                          "found stdin not a tty and no --keys: run in a terminal, or pass a scripted sequence, "
                          "e.g. --keys 'wwwwaaee<space>qq'")
    image_writer(image)  # a bad path fails before the env is built
    env = run = make_teleop_env(preset, width, height)
    if record is not None:
        from tablesim.envs.record import RecordEpisodes

        run = RecordEpisodes(env, record)
    teleop = Teleop(run, arm=arm, seed=seed)
    try:
        if mode == "keys":
            summary = teleop.run(ticks, image_writer(image))
        elif mode == "viewer":
            summary = run_viewer(teleop, image, out)
        else:
            summary = run_terminal(teleop, image, out)
    except KeyboardInterrupt:  # Ctrl-C ends a session like esc: what was recorded is kept
        summary = {"ticks": None, "steps": teleop.steps, "episodes": teleop.resets, "quit": True,
                   "last": teleop.state}
    except BaseException:
        if record is not None:
            run.abort()
        else:
            run.close()
        raise
    run.close()
    return {**summary, "record": None if record is None else Path(record), "ui": mode,
            "image": None if image is None else Path(image)}
