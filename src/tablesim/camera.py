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
from pathlib import Path

import yaml

from tablesim.errors import ConfigError, unknown
from tablesim.geometry import CameraIntrinsics, dist_coefficients

#: The thesis' head camera: 640x480 px with fy = 429.6 px = 0.895 H (a 58.4 deg vertical field of view). A
#: camera given without ``fy`` has this field of view at its own height.
DEFAULT_WIDTH, DEFAULT_HEIGHT, DEFAULT_FY = 640, 480, 429.6
HEAD_MOUNT = "head_camera"  # the camera's name in the robot's MJCF

_REAL = ("fx", "fy", "cx", "cy", "near", "far")
#: The lens coefficients' key in the files tablesim writes (BOP ``camera.json`` and ``scene_camera.json``, COCO
#: image entries): OpenCV's ``[k1, k2, p1, p2, k3]``; BOP has no field for them. Absent = an ideal pinhole.
DIST_FILE_KEY = "tablesim_dist_coeffs"


@dataclass(frozen=True)
class CameraConfig:
    """A pinhole RGB-D camera: image ``width`` x ``height`` px, K (``fx``, ``fy``, ``cx``, ``cy`` in px), depth
    sensor range ``near``..``far`` (m) and ``mount`` (the MJCF camera it is attached as).

    Left out: ``fy`` = the default camera's field of view at this height (``DEFAULT_FY * height /
    DEFAULT_HEIGHT``), ``fx = fy``, principal point at the image centre ``((W-1)/2, (H-1)/2)``.
    ``shadow_size`` (texels of the shadow map rendered with this camera; None = chosen from the width) is a
    render setting kept here because presets give it in their camera block. ``distortion``: the lens's OpenCV
    coefficients ``(k1, k2, p1, p2, k3)`` (given as 4 or 5 numbers or a mapping of those names; ``()`` = an ideal
    pinhole, the default; ``tablesim.lens`` renders it).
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
    distortion: tuple[float, ...] = ()

    def __post_init__(self):
        if not _is_whole(self.width) or not _is_whole(self.height) or self.width <= 0 or self.height <= 0:
            raise ConfigError(
                f"camera: expected a positive image size in pixels, found {self.width!r}x{self.height!r}"
            )
        self._fill_defaults()
        self._check()
        try:
            object.__setattr__(self, "distortion", dist_coefficients(self.distortion))
        except ConfigError as exc:
            raise ConfigError(f"camera.distortion: {exc}") from None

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
        bad = sorted(map(str, set(d) - set(known) - {"model"}))
        if bad:
            raise ConfigError(f"{where}: unknown keys {bad}; expected some of {known} or 'model' (a named camera: "
                              f"{', '.join(CAMERA_MODELS)})")
        if "model" in d:
            d = {**camera_model(d["model"]).fields, **{k: v for k, v in d.items() if k != "model"}}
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
        return CameraIntrinsics(self.width, self.height, self.fx, self.fy, self.cx, self.cy, self.distortion)

    def scaled(self, width: int, height: int) -> CameraConfig:
        """The same camera (same field of view) at ``width`` x ``height`` px: K scaled per axis, principal point
        by the pixel-centre convention ``(c + 0.5) * s - 0.5``; range, mount, shadow size and distortion kept (the
        coefficients act on normalized coordinates, which scaling leaves as they are)."""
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
    if key == "distortion":
        try:
            return dist_coefficients(value)
        except ConfigError as exc:
            raise ConfigError(f"{where}.distortion: {exc}") from None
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


# ----------------------------------------------------------------------------------------------------------------
# named cameras


@dataclass(frozen=True)
class CameraModel:
    """A named sensor: its camera fields (size, K in px, range in m), the tablesim depth noise model closest to
    it (``tablesim.sensors``; applied only when asked, ``--noise``) and where each value comes from."""

    name: str
    fields: dict
    noise: str
    source: str


def _d435(width: int, height: int) -> dict:
    """D435 colour camera: the datasheet's 69.4 x 42.5 deg field of view over its 16:9 sensor, at 1280x720;
    640x480 is that image scaled by 2/3 and cropped to 4:3 (fx = fy, so only the width is cut)."""
    fx = 640.0 / math.tan(math.radians(69.4 / 2))
    fy = 360.0 / math.tan(math.radians(42.5 / 2))
    s = height / 720.0
    return {"width": width, "height": height, "fx": round(fx * s, 1), "fy": round(fy * s, 1),
            "cx": (width - 1) / 2, "cy": (height - 1) / 2, "near": 0.3, "far": 3.0}


#: Named cameras for ``camera: {model: NAME}`` in a preset and ``--camera NAME``. Azure Kinect is not here: its
#: hardware specification gives the NFOV depth field of view (75 x 65 deg) of a hexagonal region, which no
#: pinhole K over 640x576 matches, and no calibrated K is on record here.
CAMERA_MODELS = {m.name: m for m in (
    CameraModel("kinect_v1", {"width": 640, "height": 480, "fx": 525.0, "fy": 525.0, "cx": 319.5, "cy": 239.5,
                              "near": 0.8, "far": 4.0}, "kinect",
                "K: the ROS openni driver's default Kinect calibration (the 'ROS default' of the TUM RGB-D "
                "benchmark's camera page); range: Kinect for Windows' default range 0.8-4 m"),
    CameraModel("kinect_v1_tum_fr1", {"width": 640, "height": 480, "fx": 517.3, "fy": 516.5, "cx": 318.6,
                                      "cy": 255.3, "near": 0.8, "far": 4.0}, "kinect",
                "K: the TUM RGB-D benchmark's calibration of its Freiburg 1 Kinect (RGB), fx != fy and an "
                "off-centre principal point as a real sensor has; range as kinect_v1"),
    CameraModel("kinect_v1_tum_fr1_lens", {"width": 640, "height": 480, "fx": 517.3, "fy": 516.5, "cx": 318.6,
                                           "cy": 255.3, "near": 0.8, "far": 4.0,
                                           "distortion": (0.2624, -0.9531, -0.0054, 0.0026, 1.1633)}, "kinect",
                "kinect_v1_tum_fr1 with its lens: the same TUM RGB-D calibration table ('Freiburg 1 RGB' row of "
                "the benchmark's file-formats page, 'Intrinsic Camera Calibration of the Kinect') gives "
                "d0..d4 = 0.2624 -0.9531 -0.0054 0.0026 1.1633, OpenCV's k1 k2 p1 p2 k3"),
    CameraModel("realsense_d435_1280", _d435(1280, 720), "kinect",
                "K: Intel RealSense D435 colour sensor field of view 69.4 x 42.5 deg (D400 datasheet) over "
                "1280x720, centred; range: the datasheet's ideal range 0.3-3 m; noise: stereo depth error grows "
                "with z^2 like the Kinect model's"),
    CameraModel("realsense_d435_640", _d435(640, 480), "kinect",
                "K: realsense_d435_1280 scaled by 2/3 and cropped to 640x480 (the SDK's 4:3 colour mode); "
                "range and noise as realsense_d435_1280"),
)}


def camera_model(name) -> CameraModel:
    """The named camera ``name``; a ConfigError listing the names when there is none."""
    if name not in CAMERA_MODELS:
        raise unknown("camera model", name, CAMERA_MODELS)
    return CAMERA_MODELS[name]


def camera_fields(spec: str | Path) -> dict:
    """The camera fields (``CameraConfig`` keys) of ``spec``: a named camera (:data:`CAMERA_MODELS`), a BOP
    ``camera.json`` (``width, height, fx, fy, cx, cy``; ``depth_scale`` is the dataset's, not the camera's; the
    lens coefficients, when it has them, as ``distortion`` or as tablesim writes them, :data:`DIST_FILE_KEY`) or a
    YAML/JSON camera block (``CameraConfig`` fields, optionally ``model``). Checked: a ConfigError names the file
    and what is wrong."""
    if str(spec) in CAMERA_MODELS:
        return dict(CAMERA_MODELS[str(spec)].fields)
    path = Path(spec)
    if path.suffix not in (".json", ".yaml", ".yml"):
        raise ConfigError(f"expected --camera to be a named camera ({', '.join(CAMERA_MODELS)}), a BOP camera.json "
                          f"or a YAML camera block, found {str(spec)!r}")
    if not path.is_file():
        raise ConfigError(f"expected a camera file at {path}, found none")
    try:
        block = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: expected a camera as JSON or YAML, found a parse error: {exc}") from exc
    if not isinstance(block, Mapping):
        raise ConfigError(f"{path}: expected a mapping of camera fields, found {block!r}")
    block = {k: v for k, v in block.items() if k != "depth_scale"}  # a BOP camera.json's dataset depth unit
    if DIST_FILE_KEY in block:  # the coefficients as tablesim writes them into a BOP camera.json
        if "distortion" in block:
            raise ConfigError(f"{path}: expected the distortion once, as 'distortion' or {DIST_FILE_KEY!r}, found both")
        block["distortion"] = block.pop(DIST_FILE_KEY)
    config = CameraConfig.from_dict(block, where=str(path))
    out = {f.name: getattr(config, f.name) for f in fields(CameraConfig)
           if f.name in ("width", "height", "fx", "fy", "cx", "cy", "near", "far") or f.name in block}
    if "distortion" in out:
        out["distortion"] = list(out["distortion"])  # plain JSON, as GenerateConfig.camera keeps it
    return out
