"""The checker's findings: each :class:`Problem`, the :class:`Problems` collector every check appends to, the
:class:`Tally` of what the files hold (for the manifest's counts and the closing line) and the printed report."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from tablesim.errors import DatasetError


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a dataset: the file it concerns (relative to the dataset root) and what is wrong."""

    path: str
    message: str

    def __str__(self) -> str:
        return f"{self.path}: {self.message}"


def format_problems(problems) -> str:
    """One problem per line, ``path: message``."""
    return "\n".join(str(p) for p in problems)


class Enough(BaseException):
    """Raised when max_problems is reached (a BaseException, so no ``except Exception`` swallows it)."""


class Problems:
    """The problems found in the dataset under ``root``, in order; :meth:`add` raises :class:`Enough` at the
    ``max_problems``-th one (``stopped`` then says so)."""

    def __init__(self, root: Path, max_problems: int | None):
        self.root = root
        self.max_problems = max_problems
        self.items: list[Problem] = []
        self.stopped = False

    def __len__(self) -> int:
        return len(self.items)

    def add(self, path, message: str) -> None:
        """A Problem about ``path`` (absolute, or relative to the root)."""
        self.items.append(Problem(self.rel(path), message))
        if self.max_problems is not None and len(self.items) >= self.max_problems:
            self.stopped = True
            raise Enough

    def rel(self, path) -> str:
        """``path`` relative to the root, with forward slashes."""
        p = Path(path)
        if p.is_absolute():
            try:
                return p.relative_to(self.root).as_posix()
            except ValueError:
                return p.as_posix()
        return p.as_posix()

    def fail(self, path, exc: Exception) -> None:
        """A Problem about ``path`` from a loader's exception, its message without the path it repeats."""
        rel = self.rel(path)
        msg = str(exc).replace(str(self.root / rel), rel)
        for prefix in (f"{rel}: ",):
            if msg.startswith(prefix):
                msg = msg[len(prefix):]
        msg = msg.replace(f" at {rel},", ",").replace(f" at {rel}", "")
        self.add(rel, msg)

    def guarded(self, path, fn, *args):
        """``fn(*args)``; a DatasetError or any unexpected error becomes a Problem about ``path`` (-> None)."""
        try:
            return fn(*args)
        except DatasetError as exc:
            self.fail(path, exc)
        except Exception as exc:  # malformed content the specific checks did not foresee: still a Problem
            self.add(path, f"expected content in tablesim's format, found something the checker could not read "
                           f"({type(exc).__name__}: {exc})")
        return None


@dataclass
class Tally:
    """What the checked files hold: ``checked`` counts samples, annotations, files, masks, poses, COCO files and
    scenes; the rest is compared with the manifest's counts (per split, per class id, visib_fract values)."""

    checked: Counter = field(default_factory=Counter)
    bop_images: Counter = field(default_factory=Counter)  # split -> images listed by scene_gt.json
    instances: Counter = field(default_factory=Counter)  # obj_id -> GTs
    visible: Counter = field(default_factory=Counter)  # obj_id -> GTs with visible pixels
    visib: list[float] = field(default_factory=list)  # every scene_gt_info.json visib_fract
    coco_visible: Counter = field(default_factory=Counter)  # category_id -> COCO annotations
    bop_incomplete: set[str] = field(default_factory=set)  # splits whose BOP files did not all load
    coco_incomplete: bool = False  # a COCO file did not load


def print_report(root, problems: Problems, tally: Tally) -> int:
    """Print each problem, then a closing line; 0 when there are none, else 1."""
    for p in problems.items:
        print(p)
    if problems.items:
        n = len(problems.items)
        more = " (stopped at --max-problems)" if problems.stopped else ""
        print(f"{n} problem{'s' if n != 1 else ''} in {root}{more}")
        return 1
    s = tally.checked
    print(f"ok: {root} ({s['samples']} samples, {s['annotations']} annotations, checked {s['files']} files: "
          f"{s['masks']} masks, {s['poses']} poses reprojected, {s['coco_files']} COCO files, "
          f"{s['scenes']} BOP scenes)")
    return 0
