"""Bad input to ``tablesim generate``: each case is refused with a tablesim error saying what was expected and what
was found, before any work (and, for a resumable run, naming ``--resume``).

Each row: a name, the extra CLI arguments, a setup that prepares ``--out`` (returns its path), the error class and
a fragment of its message.
"""

from __future__ import annotations

import errno
import json
import os
import shutil
from pathlib import Path

import pytest

from tablesim.cli import build_parser, main
from tablesim.errors import ConfigError, DatasetError, LayoutError

from conftest import SMALL_CAMERA

BASE = ["--num", "2", "--preset", "clutter", "--seed", "4", "--split", "train=0.5,val=0.5", "--shard-size", "1",
        "--width", str(SMALL_CAMERA["width"]), "--height", str(SMALL_CAMERA["height"]), "--fy", str(SMALL_CAMERA["fy"]),
        "--quiet"]


def _argv(out: Path, *extra: str) -> list[str]:
    """``generate`` arguments: the small base run, ``extra`` replacing or adding options (argparse: last wins)."""
    return ["generate", "--out", str(out), *BASE, *extra]


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    """A finished small run (2 samples, 160x120) to resume from copies of."""
    out = tmp_path_factory.mktemp("finished") / "ds"
    assert main(_argv(out)) == 0
    return out


def _copy(finished: Path, tmp: Path) -> Path:
    shutil.copytree(finished, tmp / "copy")
    return tmp / "copy"


def _file(finished, tmp):
    (tmp / "a_file").write_text("not a folder")
    return tmp / "a_file"


def _below_file(finished, tmp):
    return _file(finished, tmp) / "ds"


def _read_only(finished, tmp):
    if os.geteuid() == 0:  # root writes through any mode bits; /sys refuses even root
        if not Path("/sys").is_dir():
            pytest.skip("needs a read-only place")
        return Path("/sys/tablesim-test-out")
    (tmp / "ro").mkdir(mode=0o555)
    return tmp / "ro" / "ds"


def _full_disk(finished, tmp, monkeypatch):
    def full(path, image):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr("tablesim.dataset.sample.write_png", full)
    return tmp / "ds"


def _other_stack(finished, tmp):
    out = _copy(finished, tmp)
    stack = json.loads((out / "records" / "stack.json").read_text())
    stack["versions"]["mujoco"] = "0.0.1"
    (out / "records" / "stack.json").write_text(json.dumps(stack))
    return out


def _no_stack(finished, tmp):
    out = _copy(finished, tmp)
    (out / "records" / "stack.json").unlink()  # as an older tablesim left it
    return out


def _new(finished, tmp):
    return tmp / "ds"


CASES = [
    ("out is a file", (), _file, ConfigError, "expected --out to be a folder, found the file"),
    ("out below a file", (), _below_file, ConfigError, "below the file"),
    ("out read-only", (), _read_only, DatasetError, "rerun the same command with --resume"),
    ("disk full", (), _full_disk, DatasetError, "the disk is full"),
    ("width 0", ("--width", "0"), _new, ConfigError, "expected a positive image size in pixels, found 0x120"),
    ("fy 0", ("--fy", "0"), _new, ConfigError, "expected positive focal lengths"),
    ("empty split", ("--num", "3", "--split", "train=0.9,val=0.1"), _new, ConfigError, "gives train 3, val 0"),
    ("resume, other versions", ("--resume",), _other_stack, ConfigError, "mujoco: 0.0.1 -> "),
    ("resume, no versions recorded", ("--resume",), _no_stack, ConfigError, "recorded no versions"),
]


@pytest.mark.parametrize(("name", "extra", "setup", "error", "fragment"), CASES, ids=[c[0] for c in CASES])
def test_bad_input_is_a_clear_error(finished, tmp_path, monkeypatch, name, extra, setup, error, fragment):
    kwargs = {"monkeypatch": monkeypatch} if setup is _full_disk else {}
    out = setup(finished, tmp_path, **kwargs)
    args = build_parser().parse_args(_argv(out, *extra))
    with pytest.raises(error) as info:
        args.func(args)
    assert fragment in str(info.value)


def test_the_cli_prints_it_without_a_traceback(tmp_path, capsys):
    (tmp_path / "a_file").write_text("x")
    assert main(_argv(tmp_path / "a_file")) == 2
    err = capsys.readouterr().err
    assert err.startswith("tablesim: error: expected --out to be a folder") and "Traceback" not in err


def test_a_run_failing_on_its_first_sample_does_not_block_a_rerun(tmp_path):
    out = tmp_path / "ds"
    tiny = ["generate", "--out", str(out), "--num", "2", "--split", "train=0.5,val=0.5", "--width", "8", "--height",
            "6", "--fy", "429.6", "--quiet"]
    args = build_parser().parse_args(tiny)
    with pytest.raises(LayoutError, match="could not draw"):  # 8x6 px at the 640x480 focal length: no scene fits
        args.func(args)
    assert not out.exists() or not any(out.iterdir()), "nothing of the failed run may stay"
    assert main(_argv(out, "--num", "2")) == 0


def test_other_versions_allowed_warn_and_finish(finished, tmp_path):
    out = _other_stack(finished, tmp_path)
    with pytest.warns(RuntimeWarning, match="mujoco: 0.0.1 -> "):
        assert main(_argv(out, "--resume", "--allow-other-versions")) == 0
