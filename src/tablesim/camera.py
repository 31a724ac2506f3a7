"""``CameraConfig``: the one description of the head RGB-D camera (image size, K, sensor range, mount).

Presets (``camera:`` in ``scenes/presets/*.yaml``), the CLI's ``--width/--height/--fy``, the generator's
``GenerateConfig.camera`` overrides, the env and the learned model's slope features all read the camera from
here. ``DEFAULT_CAMERA`` is the thesis' head camera; every other size of it is ``DEFAULT_CAMERA.scaled(W, H)``
(the same field of view). Geometry-level code may import it: it pulls in no MuJoCo.

Units: pixels for the size and K (pixel centres at integers, the top-left pixel's centre is (0, 0)), metres for
the sensor range ``[near, far]`` (planar depth).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace

from tablesim.errors import ConfigError
from tablesim.geometry import CameraIntrinsics

#: The thesis' head camera: 640x480 px with fy = 429.6 px = 0.895 H (a 58.4 deg vertical field of view). A
#: camera given without ``fy`` has this field of view at its own height.
DEFAULT_WIDTH, DEFAULT_HEIGHT, DEFAULT_FY = 640, 480, 429.6
HEAD_MOUNT = "head_camera"  # the camera's name in the robot's MJCF

_REAL = ("fx", "fy", "cx", "cy", "near", "far")


@dataclass(frozen=True)
class CameraConfig:
    """A pinhole RGB-D camera: image ``width`` x ``height`` px, K (``fx``, ``fy``, ``cx``, ``cy`` in px), depth
    sensor range ``near``..``far`` (m) and ``mount`` (the MJCF camera it is attached as).

    Left out: ``fy`` = the default camera's field of view at this height (``DEFAULT_FY * height /
    DEFAULT_HEIGHT``), ``fx = fy``, principal point at the image centre ``((W-1)/2, (H-1)/2)``.
    ``shadow_size`` (texels of the shadow map rendered with this camera; None = chosen from the width) is a
    render setting kept here because presets give it in their camera block.
    """

    width: int = DEFAULT_WIDTH
    height: int = DEFAULT_HEIGHT
    fx: float | None = None
    fy: float | None = None
    cx: float | None = None
    cy: float | None = None
    near: float = 0.4
    far: float = 7.0
    mount: str = HEAD_MOUNT
    shadow_size: int | None = None

    def __post_init__(self):
        if not _is_whole(self.width) or not _is_whole(self.height) or self.width <= 0 or self.height <= 0:
            raise ConfigError(
                f"camera: expected a positive image size in pixels, found {self.width!r}x{self.height!r}"
            )
        self._fill_defaults()
        self._check()

    def _fill_defaults(self) -> None:
        """Resolve the K entries left out (None): fy from the default field of view, fx = fy, centred."""
        fy = DEFAULT_FY * self.height / DEFAULT_HEIGHT if self.fy is None else self.fy
        defaults = {"fy": fy, "fx": fy, "cx": (self.width - 1) / 2, "cy": (self.height - 1) / 2}
        for name, value in defaults.items():
            if getattr(self, name) is None:
                object.__setattr__(self, name, value)

    def _check(self) -> None:
        if not (self.fx > 0 and self.fy > 0):
            raise ConfigError(f"camera: expected positive focal lengths, found fx={self.fx}, fy={self.fy}")
        if not 0 <= self.near < self.far:
            raise ConfigError(f"camera: expected a sensor range 0 <= near < far (m), found near={self.near}, "
                              f"far={self.far}")
        if not isinstance(self.mount, str) or not self.mount:
            raise ConfigError(f"camera: expected mount to be the MJCF camera's name, found {self.mount!r}")
        if self.shadow_size is not None and (not _is_whole(self.shadow_size) or self.shadow_size <= 0):
            raise ConfigError(f"camera: expected shadow_size to be a positive number of texels, "
                              f"found {self.shadow_size!r}")

    @classmethod
    def from_dict(cls, d: Mapping, where: str = "camera") -> CameraConfig:
        """Parse a camera block (preset YAML, CLI or ``GenerateConfig.camera`` overrides merged onto it):
        keys are the field names, every one optional; ``where`` names the block in error messages."""
        if not isinstance(d, Mapping):
            raise ConfigError(f"{where}: expected a mapping of camera fields, found {d!r}")
        known = [f.name for f in fields(cls)]
        bad = sorted(map(str, set(d) - set(known)))
        if bad:
            raise ConfigError(f"{where}: unknown keys {bad}; expected some of {known}")
        return cls(**{k: _parse(where, k, v) for k, v in d.items()})

    @property
    def size(self) -> tuple[int, int]:
        """Image size ``(W, H)`` in pixels."""
        return (self.width, self.height)

    @property
    def is_centred(self) -> bool:
        """True for square pixels (fx == fy) with the principal point at the image centre (within 1e-9 px)."""
        return self.intrinsics().is_centred

    def intrinsics(self) -> CameraIntrinsics:
        """The pinhole model (size and full K) of this camera."""
        return CameraIntrinsics(self.width, self.height, self.fx, self.fy, self.cx, self.cy)

    def scaled(self, width: int, height: int) -> CameraConfig:
        """The same camera (same field of view) at ``width`` x ``height`` px: K scaled per axis, principal point
        by the pixel-centre convention ``(c + 0.5) * s - 0.5``; range, mount and shadow size kept."""
        return replace(
            self, width=width, height=height,
            fx=self.fx * width / self.width, fy=self.fy * height / self.height,
            cx=(self.cx + 0.5) * width / self.width - 0.5, cy=(self.cy + 0.5) * height / self.height - 0.5,
        )


def _is_whole(x) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _parse(where: str, key: str, value):
    """One camera field from YAML/JSON/CLI: whole numbers for sizes, numbers for K and range, text for mount."""
    if value is None and key in ("fx", "fy", "cx", "cy", "shadow_size"):
        return None
    if key == "mount":
        if not isinstance(value, str):
            raise ConfigError(f"{where}.mount: expected the MJCF camera's name (text), found {value!r}")
        return value
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    if key in _REAL:
        if not number:
            raise ConfigError(f"{where}.{key}: expected a number, found {value!r}")
        return float(value)
    if not number or not math.isfinite(value) or value != int(value):
        raise ConfigError(f"{where}.{key}: expected a whole number, found {value!r}")
    return int(value)


#: The thesis' head camera at 640x480.
DEFAULT_CAMERA = CameraConfig()
