"""Scene presets: the ``Preset`` recipe a scene is drawn from, read from ``scenes/presets/*.yaml``.

A preset names the base scene, the robot (``robot:``, one of ``ROBOTS``), the object classes and how many, the
layout (``spread`` or ``clutter``) and its parameters, the arm and light randomisation, the settling budget, the
object catalog (``catalog:``, a folder made by ``tablesim objects add``, relative to the YAML file; default the
built-in one), the head camera (a ``tablesim.camera.CameraConfig`` parsed from the YAML's ``camera:`` block) and
how objects look (``appearance:`` ``hue``, the default and the thesis', ``texture`` or ``random_texture``;
``tablesim.appearance``). Loading a preset imports no MuJoCo.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import yaml

from tablesim import paths
from tablesim.camera import DEFAULT_CAMERA, CameraConfig
from tablesim.catalog import Catalog, load_catalog
from tablesim.errors import ConfigError, unknown
from tablesim.geometry import CameraIntrinsics
from tablesim.randomize import Randomization

#: Base scenes (``scenes/<name>.xml``) and the names of their board sites objects are placed on.
SURFACE_SITES = {"table": ("workspace",), "shelf": ("workspace_0", "workspace_1")}
LAYOUTS = ("spread", "clutter")
#: Robots a scene can hold (``tablesim.robots``): the primitive Baxter-like robot (default) and the same robot
#: dressed in Rethink's meshes from robosuite's package files (the optional ``baxter`` extra).
ROBOTS = ("baxter", "baxter_mesh")

#: How objects look (``tablesim.appearance``): unique hues (the thesis), their own textures, random textures.
APPEARANCES = ("hue", "texture", "random_texture")
#: The camera block of a preset file without one.
DEFAULT_CAMERA_BLOCK = {"width": DEFAULT_CAMERA.width, "height": DEFAULT_CAMERA.height, "fy": DEFAULT_CAMERA.fy}


@dataclass(frozen=True)
class Preset:
    """A layout recipe; see ``scenes/presets/*.yaml`` for the documented fields."""

    name: str
    scene: str = "table"
    classes: tuple[str, ...] = ()
    num_objects: int = 7
    exact: bool = False
    repeats: bool = False
    layout: str = "spread"
    min_gap: float = 0.02
    cluster_radius: float = 0.11
    tilted_fraction: float = 0.3
    upright: float = 0.0
    arm_in_view: float = 0.0
    random_arms: bool = True
    random_lights: bool = True
    camera: CameraConfig = field(default_factory=CameraConfig)
    settle_time: float = 3.0
    max_redraws: int = 25
    randomize: Randomization | None = None  # domain randomization (tablesim.randomize); None: nothing drawn
    views: int = 1  # images per settled layout, each from its own camera view (needs randomize.camera)
    catalog: str | None = None  # an object catalog folder (tablesim objects add); None: the built-in one
    robot: str = "baxter"  # ROBOTS: "baxter" (primitives) | "baxter_mesh" (Rethink's meshes, needs robosuite's files)
    appearance: str = "hue"  # hue, texture or random_texture (tablesim.appearance)

    def __post_init__(self):
        if self.scene not in SURFACE_SITES:
            raise unknown("scene", self.scene, SURFACE_SITES)
        if self.layout not in LAYOUTS:
            raise unknown("layout", self.layout, LAYOUTS)
        if self.robot not in ROBOTS:
            raise unknown("robot", self.robot, ROBOTS)
        if self.appearance not in APPEARANCES:
            raise unknown("appearance", self.appearance, APPEARANCES)
        if not isinstance(self.num_objects, int) or self.num_objects < 1:
            raise ConfigError(f"expected num_objects >= 1, found {self.num_objects!r}")
        if not self.classes:
            raise ConfigError(f"preset {self.name!r}: expected a non-empty list of classes, found none")
        if not self.repeats and self.exact and self.num_objects > len(self.classes):
            raise ConfigError(
                f"preset {self.name!r}: {self.num_objects} objects without repeats need as many classes, "
                f"found {len(self.classes)}: {', '.join(self.classes)}"
            )
        if not isinstance(self.views, int) or isinstance(self.views, bool) or self.views < 1:
            raise ConfigError(f"preset {self.name!r}: expected views >= 1 (images per layout), found {self.views!r}")
        if self.views > 1 and (self.randomize is None or self.randomize.camera is None):
            raise ConfigError(f"preset {self.name!r}: views: {self.views} needs a randomize.camera block (each view "
                              "draws its camera from its ranges), found none")
        if not isinstance(self.camera, CameraConfig):
            raise ConfigError(f"preset {self.name!r}: expected camera to be a CameraConfig, found {self.camera!r}")

    def object_catalog(self) -> Catalog:
        """The catalog the preset's classes come from (``catalog:``, else tablesim's built-in one)."""
        return load_catalog(self.catalog)

    def intrinsics(self) -> CameraIntrinsics:
        """The head camera as the renderer draws it: size and full K (any fx, fy and principal point;
        ``tablesim.render.set_camera``)."""
        return self.camera.intrinsics()

    def shadow_size(self) -> int:
        """Shadow-map side in texels: ``camera.shadow_size`` if given, else 4096 at 640 px image width scaled
        with the width to a power of two (at least 1024). The map dominates the colour pass on a software
        renderer (at 320x240: 128 ms with 4096, 67 ms with 2048), and a smaller image needs no finer one."""
        if self.camera.shadow_size is not None:
            return self.camera.shadow_size
        return int(max(1024, min(4096, 2 ** round(math.log2(4096 * self.camera.width / 640)))))


def preset_names() -> list[str]:
    return sorted(p.stem for p in (paths.scenes_dir() / "presets").glob("*.yaml"))


def load_preset(name_or_path: str | Path, **overrides) -> Preset:
    """A ``Preset`` by name (``thesis``, ``clutter``, ``grasp4``, ``shelf``) or from a YAML file path.

    ``overrides`` replace fields (e.g. ``num_objects=3``); a ``camera`` override is either a dict whose keys
    replace those of the YAML's camera block before it is parsed (``{"width": 320, "height": 240, "fy": 214.8}``;
    a new width/height without fx/fy/cx/cy keeps the preset's field of view) or a whole ``CameraConfig``.
    """
    path = _preset_path(name_or_path)
    raw = _read_yaml(path)
    known = {f.name for f in fields(Preset)}
    bad = sorted(set(raw) - known)
    if bad:
        raise ConfigError(
            f"preset file {path}: unknown keys {bad}; expected some of {sorted(known - {'name'})}"
        )
    raw["classes"] = tuple(raw.get("classes", ()))
    if raw.get("catalog") is not None:  # relative to the YAML file
        raw["catalog"] = str((path.parent / str(raw["catalog"])).resolve())
    block = raw.get("camera")
    raw["camera"] = _camera(path.stem, DEFAULT_CAMERA_BLOCK if block is None else block, overrides.pop("camera", {}))
    if raw.get("randomize") is not None:
        raw["randomize"] = Randomization.from_dict(raw["randomize"], f"preset {path.stem!r} randomize", path.parent)
    preset = replace(Preset(name=path.stem, **raw), **overrides)
    jitter = preset.randomize.camera if preset.randomize is not None else None
    if jitter is not None and jitter.focal is not None and preset.camera.distortion:
        raise ConfigError(f"preset {path.stem!r}: randomize.camera.focal scales a pinhole K, but the camera has lens "
                          f"distortion {list(preset.camera.distortion)}; drop one of them")
    return preset


def _preset_path(name_or_path: str | Path) -> Path:
    path = Path(name_or_path)
    if path.suffix not in (".yaml", ".yml"):
        path = paths.scenes_dir() / "presets" / f"{name_or_path}.yaml"
        if not path.is_file():
            raise unknown("preset", name_or_path, preset_names())
    if not path.is_file():
        raise ConfigError(f"expected a preset YAML file at {path}, found none")
    return path


def _read_yaml(path: Path) -> dict:
    try:
        raw = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise ConfigError(f"preset file {path} is not valid YAML: {exc}") from exc
    if not isinstance(raw, dict):
        raise ConfigError(f"preset file {path}: expected a mapping of preset fields, found {raw!r}")
    return raw


def _camera(name: str, block, override) -> CameraConfig:
    """The preset's camera: ``override`` itself when it is a ``CameraConfig``, else the YAML ``block`` with the
    override dict's keys replaced, parsed."""
    if isinstance(override, CameraConfig):
        return override
    where = f"preset {name!r} camera"
    for what, d in (("block", block), ("override", override)):
        if not isinstance(d, Mapping):
            raise ConfigError(f"{where}: expected the {what} to be a mapping of camera fields, found {d!r}")
    camera = CameraConfig.from_dict({**block, **override}, where=where)
    if {"width", "height"} & set(override) and not {"fx", "fy", "cx", "cy"} & set(override):
        return _same_view(CameraConfig.from_dict({**block, **override, "width": block.get("width", camera.width),
                                                  "height": block.get("height", camera.height)}, where=where),
                          camera.width, camera.height)
    return camera


def _same_view(camera: CameraConfig, width: int, height: int) -> CameraConfig:
    """``camera`` at another image size with the same vertical field of view (fy scaled with the height; fx = fy
    and a centred principal point kept where the camera has them): a new size alone never zooms the view."""
    scaled = camera.scaled(width, height)
    if camera.fx == camera.fy:
        scaled = replace(scaled, fx=scaled.fy)
    if camera.is_centred:
        scaled = replace(scaled, cx=(width - 1) / 2.0, cy=(height - 1) / 2.0)
    return scaled
