"""Domain randomization of a scene: a preset's ``randomize:`` block, drawn per sample, applied to the MjSpec.

    randomize:
      camera:    {pan: [-0.15, 0.15], tilt: [-0.06, 0.06], roll: [-0.03, 0.03], shift: 0.03, focal: [0.85, 1.3]}
      lights:    {count: [1, 4], intensity: [0.3, 0.9], temperature: [2700, 7500], ambient: [0.05, 0.35],
                  shadows: 0.7}
      materials: {table: [checker, gradient, noise, flat], floor: [checker, noise, flat], textures: DIR,
                  image_share: 0.3, object_specular: [0, 0.5], object_shininess: [0, 1]}
      distractors: {count: [0, 3], size: [0.015, 0.05], shapes: [box, sphere, cylinder, capsule, ellipsoid]}

Every sub-block and key is optional; a preset without ``randomize:`` draws nothing, so its samples keep their
bytes. Draws come from the sample's scene generator, in a fixed order (camera, lights, materials, distractor
shapes; their places after them, ``tablesim.scene``), right after
the thesis' key/fill light draw; :func:`draw` returns plain data (``Randomized``) that :func:`apply` writes into
the spec and ``tablesim.scene`` records beside the sample.

- **camera** (radians, metres): ``pan`` turns the head (the robot's ``head_pan`` joint, so the camera moves as
  Baxter's does); ``tilt`` and ``roll`` turn the camera about its own x (down is positive) and z axes on its
  mount; ``shift`` moves it up to that far along each axis of its mount frame (uniform). ``focal`` (optional)
  scales both focal lengths of the preset's K by one factor drawn per view (uniform; the principal point and the
  image size stay), as another sensor's lens would: each image's ``cam_K`` is the one it was drawn with. Without
  ``focal`` the K stays the preset's (a camera of another fixed K is a preset's ``camera:`` block); a camera with
  lens distortion takes no ``focal``.
- **lights**: ``count`` lights (an int range), the first directional (casting a shadow with probability
  ``shadows``), the others point lights without shadows, each from a random direction 35-85 deg above the
  horizon (any azimuth), aimed at the scene centre, of diffuse ``intensity`` and a black-body colour of
  ``temperature`` (K, :func:`blackbody_rgb`); the head light's ambient level is ``ambient``. The base scene's
  key and fill lights become the first two (the fill one off when ``count`` is 1).
- **materials**: the table (or shelf boards) and floor get a MuJoCo procedural texture of a kind from their list
  (``checker``, ``gradient``, ``noise``: flat with random speckles, ``flat``: one colour) in two random colours,
  or, with probability ``image_share``, an image from ``textures`` (PNG files, sorted by name; relative to the
  preset file). Their hues join the background's, so object hues stay clear of them (the thesis' rule).
  ``object_specular`` and ``object_shininess`` (MuJoCo material values in [0, 1]; each optional) give every
  object its own material finish, drawn per object (uniform) from the sample's stream *after* every other draw
  of the scene (the arm poses included, :func:`draw_object_finish`), so a preset without them keeps its bytes;
  the objects keep their unique hue colours (geom rgba overrides the material's).
- **distractors**: ``count`` unlabelled MuJoCo primitives (``shapes``; half sizes uniform in ``size`` m, grey to
  muted colours, saturation at most ``DISTRACTOR_MAX_SATURATION``) dropped on the boards clear of the labelled
  objects. They are in rgb and depth and hide what is behind them (visible masks and ``visib_fract`` account
  for them), are never annotated, and each record counts them (``distractors``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from tablesim.errors import ConfigError
from tablesim.geometry import hsv255_to_rgb

TEXTURE_KINDS = ("checker", "gradient", "noise", "flat")
DISTRACTOR_SHAPES = ("box", "sphere", "cylinder", "capsule", "ellipsoid")
DISTRACTOR_MAX_SATURATION = 90.0  # of 255: distractors stay muted, so the thesis' hue rule keeps its meaning
#: The base scenes' materials that ``materials`` re-textures, per role.
MATERIALS = {"table": ("scene_table", "scene_shelf"), "floor": ("scene_floor",)}
LIGHT_ELEVATION_DEG = (35.0, 85.0)
LIGHT_DISTANCE_M = (1.5, 3.0)
TEXTURE_PX = 256  # side of a procedural texture image
#: Black-body colours are sampled at these wavelengths (nm) for red, green and blue.
RGB_WAVELENGTHS_NM = (610.0, 550.0, 465.0)


def _range(d: Mapping, key: str, where: str, default, lo=-math.inf, hi=math.inf, whole=False):
    v = d.get(key, default)
    if v is None:
        return None
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        v = [v, v]
    ok = (isinstance(v, (list, tuple)) and len(v) == 2
          and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v))
    if not ok or not (lo <= v[0] <= v[1] <= hi) or (whole and any(int(x) != x for x in v)):
        kind = "whole numbers" if whole else "numbers"
        raise ConfigError(f"{where}.{key}: expected [low, high] {kind} with {lo} <= low <= high <= {hi}, found {v!r}")
    return (int(v[0]), int(v[1])) if whole else (float(v[0]), float(v[1]))


def _keys(d, allowed, where: str) -> Mapping:
    if d is None:
        return {}
    if not isinstance(d, Mapping):
        raise ConfigError(f"{where}: expected a mapping, found {d!r}")
    bad = sorted(map(str, set(d) - set(allowed)))
    if bad:
        raise ConfigError(f"{where}: unknown keys {bad}; expected some of {sorted(allowed)}")
    return d


@dataclass(frozen=True)
class CameraJitter:
    pan: tuple[float, float] = (0.0, 0.0)
    tilt: tuple[float, float] = (0.0, 0.0)
    roll: tuple[float, float] = (0.0, 0.0)
    shift: float = 0.0
    focal: tuple[float, float] | None = None  # scale of fx and fy; None: the preset's K (nothing drawn)


@dataclass(frozen=True)
class LightRandomization:
    count: tuple[int, int] = (1, 4)
    intensity: tuple[float, float] = (0.3, 0.9)
    temperature: tuple[float, float] = (2700.0, 7500.0)
    ambient: tuple[float, float] = (0.05, 0.35)
    shadows: float = 0.7


@dataclass(frozen=True)
class MaterialRandomization:
    table: tuple[str, ...] = TEXTURE_KINDS
    floor: tuple[str, ...] = TEXTURE_KINDS
    textures: tuple[Path, ...] = ()
    image_share: float = 0.0
    object_specular: tuple[float, float] | None = None  # None: the objects keep MuJoCo's default finish
    object_shininess: tuple[float, float] | None = None

    @property
    def object_finish(self) -> bool:
        """Whether objects get a drawn material finish (specular and/or shininess)."""
        return self.object_specular is not None or self.object_shininess is not None


@dataclass(frozen=True)
class DistractorRandomization:
    count: tuple[int, int] = (0, 3)
    size: tuple[float, float] = (0.015, 0.05)
    shapes: tuple[str, ...] = DISTRACTOR_SHAPES


@dataclass(frozen=True)
class Randomization:
    """A preset's ``randomize:`` block, parsed; a part left out is None (nothing drawn for it)."""

    camera: CameraJitter | None = None
    lights: LightRandomization | None = None
    materials: MaterialRandomization | None = None
    distractors: DistractorRandomization | None = None

    @classmethod
    def from_dict(cls, d, where: str = "randomize", base: Path | None = None) -> Randomization:
        """Parse the block; ``base`` the folder a relative ``textures`` folder is taken from."""
        d = _keys(d, ("camera", "lights", "materials", "distractors"), where)
        return cls(camera=_camera(d["camera"], f"{where}.camera") if "camera" in d else None,
                   lights=_lights(d["lights"], f"{where}.lights") if "lights" in d else None,
                   materials=_materials(d["materials"], f"{where}.materials", base) if "materials" in d else None,
                   distractors=_distractors(d["distractors"], f"{where}.distractors") if "distractors" in d else None)


def _camera(d, where: str) -> CameraJitter:
    d = _keys(d, ("pan", "tilt", "roll", "shift", "focal"), where)
    shift = _range(d, "shift", where, 0.0, 0.0, 0.2)
    return CameraJitter(_range(d, "pan", where, 0.0, -1.39, 1.39), _range(d, "tilt", where, 0.0, -0.5, 0.5),
                        _range(d, "roll", where, 0.0, -0.5, 0.5), shift[1], _range(d, "focal", where, None, 0.5, 2.0))


def _lights(d, where: str) -> LightRandomization:
    d = _keys(d, ("count", "intensity", "temperature", "ambient", "shadows"), where)
    shadows = _range(d, "shadows", where, 0.7, 0.0, 1.0)
    return LightRandomization(_range(d, "count", where, [1, 4], 1, 4, whole=True),
                              _range(d, "intensity", where, [0.3, 0.9], 0.0, 2.0),
                              _range(d, "temperature", where, [2700, 7500], 1000.0, 20000.0),
                              _range(d, "ambient", where, [0.05, 0.35], 0.0, 1.0), shadows[1])


def _materials(d, where: str, base: Path | None) -> MaterialRandomization:
    d = _keys(d, ("table", "floor", "textures", "image_share", "object_specular", "object_shininess"), where)
    kinds = {}
    for role in ("table", "floor"):
        v = d.get(role, list(TEXTURE_KINDS))
        if isinstance(v, str):
            v = [v]
        if not isinstance(v, (list, tuple)) or not v or any(k not in TEXTURE_KINDS for k in v):
            raise ConfigError(f"{where}.{role}: expected a list of texture kinds from {list(TEXTURE_KINDS)}, "
                              f"found {v!r}")
        kinds[role] = tuple(v)
    files: tuple[Path, ...] = ()
    if d.get("textures") is not None:
        folder = Path(d["textures"])
        folder = folder if folder.is_absolute() or base is None else base / folder
        files = tuple(sorted(folder.glob("*.png"))) if folder.is_dir() else ()
        if not files:
            raise ConfigError(f"{where}.textures: expected a folder with PNG images, found none at {folder}")
    share = _range(d, "image_share", where, 0.3 if files else 0.0, 0.0, 1.0)[1]
    if share > 0 and not files:
        raise ConfigError(f"{where}.image_share: {share} of the materials should be images, but no textures "
                          "folder is given")
    return MaterialRandomization(kinds["table"], kinds["floor"], files, share,
                                 _range(d, "object_specular", where, None, 0.0, 1.0),
                                 _range(d, "object_shininess", where, None, 0.0, 1.0))


def _distractors(d, where: str) -> DistractorRandomization:
    d = _keys(d, ("count", "size", "shapes"), where)
    shapes = d.get("shapes", list(DISTRACTOR_SHAPES))
    shapes = [shapes] if isinstance(shapes, str) else shapes
    if not isinstance(shapes, (list, tuple)) or not shapes or any(x not in DISTRACTOR_SHAPES for x in shapes):
        raise ConfigError(f"{where}.shapes: expected a list of shapes from {list(DISTRACTOR_SHAPES)}, found {shapes!r}")
    return DistractorRandomization(_range(d, "count", where, [0, 3], 0, 12, whole=True),
                                   _range(d, "size", where, [0.015, 0.05], 0.005, 0.15), tuple(shapes))


# --------------------------------------------------------------------------------------------------- drawing


@dataclass(frozen=True)
class Light:
    """One light: ``dir`` (3,) unit, world; ``pos`` (3,) m; ``rgb`` (3,) diffuse; ``directional``, ``shadow``."""

    pos: tuple[float, float, float]
    dir: tuple[float, float, float]
    rgb: tuple[float, float, float]
    directional: bool
    shadow: bool


@dataclass(frozen=True)
class Texture:
    """One material's look: ``kind`` (a :data:`TEXTURE_KINDS` entry or ``image``), two colours (rgb in [0, 1]),
    ``repeat`` (texture repeats per metre), ``file`` for an image."""

    kind: str
    rgb1: tuple[float, float, float]
    rgb2: tuple[float, float, float]
    repeat: float
    file: str | None = None


@dataclass(frozen=True)
class Distractor:
    """One unlabelled primitive: ``shape`` (a :data:`DISTRACTOR_SHAPES` entry), MuJoCo ``size`` (3,) m (half
    sizes; radius first for round shapes), ``rgb`` in [0, 1], ``radius`` m of its footprint disc."""

    shape: str
    size: tuple[float, float, float]
    rgb: tuple[float, float, float]
    radius: float


@dataclass(frozen=True)
class Finish:
    """One object's material finish: MuJoCo ``specular`` and ``shininess`` in [0, 1] (None: MuJoCo's default)."""

    specular: float | None = None
    shininess: float | None = None


@dataclass(frozen=True)
class CameraView:
    """Where the camera looks in one image: head ``pan`` (rad, the ``head_pan`` joint), ``tilt`` and ``roll``
    (rad, about the camera's own x and viewing axes on its mount), ``shift`` (3,) m in the mount frame and
    ``focal``, the factor on the preset's focal lengths."""

    pan: float = 0.0
    tilt: float = 0.0
    roll: float = 0.0
    shift: tuple[float, float, float] = (0.0, 0.0, 0.0)
    focal: float = 1.0


@dataclass(frozen=True)
class Randomized:
    """What one sample drew (plain data; JSON-ready with ``dataclasses.asdict``)."""

    view: CameraView = CameraView()
    lights: tuple[Light, ...] = ()
    ambient: float | None = None
    textures: dict = field(default_factory=dict)  # role -> Texture
    distractors: tuple[Distractor, ...] = ()
    object_finish: tuple[Finish, ...] = ()  # per object (instance id order), drawn last (draw_object_finish)

    def colours(self) -> np.ndarray:
        """(n, 3) rgb in [0, 1] of the drawn procedural textures (images left out): background colours."""
        rgb = [c for t in self.textures.values() for c in (t.rgb1, t.rgb2) if t.kind != "image"]
        return np.asarray(rgb, dtype=np.float64).reshape(-1, 3)


def blackbody_rgb(kelvin: float) -> np.ndarray:
    """The colour (3,) of a black body at ``kelvin``, Planck's law at :data:`RGB_WAVELENGTHS_NM`, scaled so the
    largest channel is 1 (a 6500 K light is nearly white, 2700 K orange)."""
    h, c, k = 6.62607015e-34, 2.99792458e8, 1.380649e-23
    lam = np.asarray(RGB_WAVELENGTHS_NM) * 1e-9
    radiance = 1.0 / (lam**5 * np.expm1(h * c / (lam * k * float(kelvin))))
    return radiance / radiance.max()


def draw(rand: Randomization, rng: np.random.Generator, centre) -> Randomized:
    """One sample's draw of ``rand`` (camera, then lights, then materials) around the scene ``centre`` (3,)."""
    out: dict = {}
    if rand.camera is not None:
        out["view"] = draw_view(rand.camera, rng)
    if rand.lights is not None:
        out.update(_draw_lights(rand.lights, rng, np.asarray(centre, dtype=float)))
    if rand.materials is not None:
        out["textures"] = {role: _draw_texture(rand.materials, getattr(rand.materials, role), rng)
                           for role in ("table", "floor")}
    if rand.distractors is not None:
        r = rand.distractors
        out["distractors"] = tuple(_draw_distractor(r, rng) for _ in range(int(rng.integers(r.count[0],
                                                                                           r.count[1] + 1))))
    return Randomized(**out)


def draw_object_finish(m: MaterialRandomization, rng: np.random.Generator, n: int) -> tuple[Finish, ...]:
    """The finish of ``n`` objects, per object specular then shininess (each only when its range is given); no
    draw at all when neither is. Called after every other draw of a scene, so adding it changes nothing before."""
    out = []
    for _ in range(n if m.object_finish else 0):
        spec = float(rng.uniform(*m.object_specular)) if m.object_specular is not None else None
        shin = float(rng.uniform(*m.object_shininess)) if m.object_shininess is not None else None
        out.append(Finish(spec, shin))
    return tuple(out)


def object_material(i: int) -> str:
    """The MjSpec material name of object ``i`` (1-based) when objects get a finish."""
    return f"object_finish_{i:02d}"


def apply_object_finish(model, finish: tuple[Finish, ...]) -> None:
    """Write the drawn finishes into the compiled ``model``'s object materials (:func:`object_material`)."""
    import mujoco

    for i, f in enumerate(finish, start=1):
        mat = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_MATERIAL, object_material(i))
        if mat < 0:
            raise ConfigError(f"expected the material {object_material(i)!r} of object {i} in the model, found none")
        if f.specular is not None:
            model.mat_specular[mat] = f.specular
        if f.shininess is not None:
            model.mat_shininess[mat] = f.shininess


def _draw_distractor(r: DistractorRandomization, rng: np.random.Generator) -> Distractor:
    shape = r.shapes[int(rng.integers(len(r.shapes)))]
    a, b, c = (float(x) for x in rng.uniform(*r.size, size=3))
    size = {"box": (a, b, c), "sphere": (a, 0.0, 0.0), "cylinder": (a, b, 0.0), "capsule": (a, b, 0.0),
            "ellipsoid": (a, b, c)}[shape]
    radius = {"box": math.hypot(a, b), "sphere": a, "cylinder": a, "capsule": a + b, "ellipsoid": max(a, b, c)}[shape]
    hsv = [rng.uniform(0, 360), rng.uniform(0, DISTRACTOR_MAX_SATURATION), rng.uniform(50, 230)]
    rgb = tuple(float(x) for x in hsv255_to_rgb(np.array([hsv]))[0])
    return Distractor(shape, size, rgb, float(radius))


def draw_view(c: CameraJitter, rng: np.random.Generator) -> CameraView:
    """One camera view within the jitter ranges ``c`` (the focal factor drawn last, and only when asked, so the
    other draws and the presets without it keep their streams)."""
    view = CameraView(pan=float(rng.uniform(*c.pan)), tilt=float(rng.uniform(*c.tilt)),
                      roll=float(rng.uniform(*c.roll)),
                      shift=tuple(float(x) for x in rng.uniform(-c.shift, c.shift, size=3)))
    return view if c.focal is None else replace(view, focal=float(rng.uniform(*c.focal)))


def _draw_lights(r: LightRandomization, rng: np.random.Generator, centre: np.ndarray) -> dict:
    lights = []
    for i in range(int(rng.integers(r.count[0], r.count[1] + 1))):
        az = rng.uniform(-math.pi, math.pi)
        el = math.radians(rng.uniform(*LIGHT_ELEVATION_DEG))
        up = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
        pos = centre + rng.uniform(*LIGHT_DISTANCE_M) * up
        rgb = rng.uniform(*r.intensity) * blackbody_rgb(rng.uniform(*r.temperature))
        shadow = bool(i == 0 and rng.uniform() < r.shadows)
        lights.append(Light(tuple(pos), tuple(-up), tuple(float(x) for x in rgb), i == 0, shadow))
    return {"lights": tuple(lights), "ambient": float(rng.uniform(*r.ambient))}


def _draw_texture(m: MaterialRandomization, kinds: tuple[str, ...], rng: np.random.Generator) -> Texture:
    image = bool(m.textures) and rng.uniform() < m.image_share
    kind = "image" if image else kinds[int(rng.integers(len(kinds)))]
    hsv = np.column_stack([rng.uniform(0, 360, 2), rng.uniform(0, 160, 2), rng.uniform(60, 230, 2)])
    rgb1, rgb2 = (tuple(float(x) for x in c) for c in hsv255_to_rgb(hsv))
    repeat = float(rng.uniform(2.0, 12.0))
    file = str(m.textures[int(rng.integers(len(m.textures)))]) if image else None
    return Texture(kind, rgb1, rgb2, repeat, file)


#: Procedural textures of objects under a preset's ``appearance: random_texture`` (``tablesim.appearance``).
OBJECT_TEXTURE_KINDS = ("checker", "gradient", "noise")
OBJECT_TEXTURE_REPEAT = (8.0, 30.0)  # texture repeats per metre: checker squares of 1.7-6 cm
OBJECT_NOISE_SHARE = (0.1, 0.4)  # share of a noise texture's pixels in the second colour


def draw_object_texture(rng: np.random.Generator) -> Texture:
    """One object's procedural texture: a kind of :data:`OBJECT_TEXTURE_KINDS` and two random colours (any hue,
    saturation 60-255 and value 60-230 of 255), ``repeat`` in :data:`OBJECT_TEXTURE_REPEAT` per metre."""
    kind = OBJECT_TEXTURE_KINDS[int(rng.integers(len(OBJECT_TEXTURE_KINDS)))]
    hsv = np.column_stack([rng.uniform(0, 360, 2), rng.uniform(60, 255, 2), rng.uniform(60, 230, 2)])
    rgb1, rgb2 = (tuple(float(x) for x in c) for c in hsv255_to_rgb(hsv))
    return Texture(kind, rgb1, rgb2, float(rng.uniform(*OBJECT_TEXTURE_REPEAT)))


def texture_pixels(tex: Texture, size: int, rng: np.random.Generator) -> np.ndarray:
    """(size, size, 3) uint8 image of a procedural ``tex`` that tiles seamlessly: ``checker`` 2 x 2 squares (as
    MuJoCo's builtin), ``gradient`` rgb1 -> rgb2 -> rgb1 down the rows, ``noise`` rgb1 with a random share of pixels
    (drawn from ``rng``) in rgb2, ``flat`` rgb1."""
    c1, c2 = np.asarray(tex.rgb1), np.asarray(tex.rgb2)
    k = np.arange(size)
    if tex.kind == "checker":
        w = (((k[:, None] * 2) // size + (k[None, :] * 2) // size) % 2).astype(float)
    elif tex.kind == "gradient":
        w = np.repeat((1 - np.abs(2 * (k + 0.5) / size - 1))[:, None], size, axis=1)
    elif tex.kind == "noise":
        w = (rng.uniform(size=(size, size)) < rng.uniform(*OBJECT_NOISE_SHARE)).astype(float)
    else:
        w = np.zeros((size, size))
    rgb = (1 - w)[..., None] * c1 + w[..., None] * c2
    return np.clip(np.round(rgb * 255), 0, 255).astype(np.uint8)


# -------------------------------------------------------------------------------------------------- applying


def apply(spec, drawn: Randomized) -> None:
    """Write ``drawn``'s lights and materials into the MjSpec ``spec`` (before compiling). The camera view is
    set on the compiled model (:func:`view_pose`, ``tablesim.scene``), so several views share one model."""
    import mujoco

    if drawn.lights:
        _set_lights(spec, drawn)
    for role, tex in drawn.textures.items():
        for name in MATERIALS[role]:
            mat = spec.material(name)
            if mat is not None:
                _texture(spec, mujoco, mat, tex, f"randomized_{name}")


def view_pose(R_mount: np.ndarray, pos_mount: np.ndarray, view: CameraView) -> tuple[np.ndarray, np.ndarray]:
    """The camera's (R (3, 3), pos (3,)) in its parent body after ``view``'s tilt, roll and shift of the mount
    ``R_mount``, ``pos_mount`` (MuJoCo's camera frame: x right, y up, looking along -z; a positive tilt looks
    down)."""
    t, r = view.tilt, view.roll
    tilt = np.array([[1, 0, 0], [0, math.cos(t), math.sin(t)], [0, -math.sin(t), math.cos(t)]])
    roll = np.array([[math.cos(r), -math.sin(r), 0], [math.sin(r), math.cos(r), 0], [0, 0, 1]])
    return R_mount @ tilt @ roll, np.asarray(pos_mount, float) + np.asarray(view.shift, float)


def _set_lights(spec, drawn: Randomized) -> None:
    import mujoco

    base = [spec.light("key_light"), spec.light("fill_light")]
    for i, light in enumerate(drawn.lights):
        el = base[i] if i < len(base) and base[i] is not None else spec.worldbody.add_light(name=f"random_light_{i}")
        el.type = mujoco.mjtLightType.mjLIGHT_DIRECTIONAL if light.directional else mujoco.mjtLightType.mjLIGHT_POINT
        el.pos, el.dir = list(light.pos), list(light.dir)
        el.diffuse, el.specular = list(light.rgb), [0.1 * x for x in light.rgb]
        el.castshadow = light.shadow
    for el in base[len(drawn.lights):]:
        if el is not None:
            el.diffuse, el.specular, el.castshadow = [0.0] * 3, [0.0] * 3, False
    spec.visual.headlight.ambient = [drawn.ambient] * 3


def _texture(spec, mujoco, mat, tex: Texture, name: str) -> None:
    kw = {"name": name, "type": mujoco.mjtTexture.mjTEXTURE_2D}
    if tex.kind == "image":
        kw["file"] = tex.file
    else:
        builtin = {"checker": mujoco.mjtBuiltin.mjBUILTIN_CHECKER, "gradient": mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
                   "noise": mujoco.mjtBuiltin.mjBUILTIN_FLAT, "flat": mujoco.mjtBuiltin.mjBUILTIN_FLAT}[tex.kind]
        kw.update(builtin=builtin, width=TEXTURE_PX, height=TEXTURE_PX, rgb1=list(tex.rgb1), rgb2=list(tex.rgb2))
        if tex.kind == "noise":
            kw.update(random=0.05, markrgb=list(tex.rgb2))
    spec.add_texture(**kw)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = name
    mat.texrepeat = [tex.repeat, tex.repeat]
    mat.texuniform = True
    mat.rgba = [1.0, 1.0, 1.0, 1.0]
