"""Where tablesim's data files live: ``assets/`` (meshes, robot) and ``scenes/`` (worlds, presets).

They sit at the top of the repository, beside ``src/``. Set ``TABLESIM_ROOT`` to use another copy.
"""

from __future__ import annotations

import os
from pathlib import Path

from tablesim.errors import AssetError


def root() -> Path:
    """The folder that holds ``assets/`` and ``scenes/``."""
    env = os.environ.get("TABLESIM_ROOT")
    candidate = Path(env) if env else Path(__file__).resolve().parents[2]
    if not (candidate / "assets").is_dir() or not (candidate / "scenes").is_dir():
        raise AssetError(
            f"expected tablesim's assets/ and scenes/ folders under {candidate}, found none; "
            "install tablesim from a checkout (pip install -e .) or set TABLESIM_ROOT to the repository root"
        )
    return candidate


def assets_dir() -> Path:
    return root() / "assets"


def scenes_dir() -> Path:
    return root() / "scenes"
