"""The scene model: what to draw, from where, under which light and GL state.

This is the contract every backend renders (``render(scene, backend=...)``) and every tool
reads. Defaults are the exercise's program setup (``docs/SCENES.md``): 1280 x 720, a 60 degree
perspective with planes 0.1 and 100, the orbit camera at radius 10, the seed's light, clear
colour 0.2, depth test and back-face culling on, sRGB output.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np

from . import vmlib
from .errors import LimitError, SceneError, SingularMatrixError
from .mesh import SimpleMeshData
from .pipeline.depth import SEQ_LIMIT
from .wording import plural

F32 = np.float32

SHADINGS = ("lit", "normals")
#: Largest accepted image side and pixel count; beyond them a render needs tens of GiB.
MAX_SIDE = 16384
MAX_PIXELS = 1 << 26


def _floats(value, what: str) -> np.ndarray:
    try:
        with np.errstate(over="ignore"):
            return np.asarray(value, dtype=F32)
    except (TypeError, ValueError):
        raise SceneError(f"{what}: expected numbers, got {value!r}") from None


def _matrix44(value, what: str) -> np.ndarray:
    m = _floats(value, what)
    if m.shape != (4, 4):
        raise SceneError(f"{what}: expected a (4, 4) matrix, got shape {m.shape}")
    if not np.all(np.isfinite(m)):
        raise SceneError(f"{what}: matrix has non-finite entries:\n{m}")
    return np.ascontiguousarray(m)


def _vec3(value, what: str) -> np.ndarray:
    v = _floats(value, what)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise SceneError(f"{what}: expected 3 finite numbers, got {value!r}")
    return v


def _short(v) -> str:
    """Numbers for a repr: 4 significant digits, no array syntax."""
    a = np.asarray(v, dtype=np.float64)
    if a.ndim == 0:
        return f"{float(a):.4g}"
    if a.ndim == 1 and a.size == 3 and np.all(a == a[0]):  # a grey
        return _short(a[0])
    return "(" + ", ".join(_short(x) for x in a) + ")"


def _short_matrix(m) -> str:
    """``identity``, ``translate(x, y, z)`` or the rows, for a repr."""
    m = np.asarray(m)
    if np.array_equal(m, np.eye(len(m))):
        return "identity"
    if m.shape == (4, 4) and np.array_equal(m[:3, :3], np.eye(3)) and np.array_equal(m[3], [0, 0, 0, 1]):
        return f"translate{_short(m[:3, 3])}"
    return "[" + ", ".join(_short(row) for row in m) + "]"


@dataclass(frozen=True, eq=False)
class Draw:
    """One draw call: a mesh, its ``model2world`` (4, 4) float32, and its fragment shader.

    A mesh with ``indices`` is drawn indexed (``glDrawElements``), otherwise as a soup
    (``glDrawArrays``). ``shading`` is ``"lit"`` (``default.frag``) or ``"normals"`` (the
    exercise's debug shader, section 1.2).

    Three fields describe a program that differs from the seed's, for
    :mod:`softraster.diagnose` to render a known mistake; their defaults are the seed's:
    ``normal_matrix_override`` (3, 3) is uploaded as ``uNormalMatrix`` instead of the inverse
    transpose of ``model2world``'s upper 3x3; ``renormalize=False`` drops the fragment
    shader's ``normalize(v2fNormal)``; ``output_gamma`` (a float) ends the fragment shader
    with ``oColor = pow(oColor, vec3(1 / output_gamma))``.
    """

    mesh: SimpleMeshData
    model2world: np.ndarray = field(default_factory=vmlib.identity)
    shading: str = "lit"
    normal_matrix_override: np.ndarray | None = None
    renormalize: bool = True
    output_gamma: float | None = None

    def __post_init__(self):
        if not isinstance(self.mesh, SimpleMeshData):
            raise SceneError(f"Draw.mesh: expected a SimpleMeshData, got {type(self.mesh).__name__}")
        object.__setattr__(self, "model2world", _matrix44(self.model2world, "Draw.model2world"))
        if self.shading not in SHADINGS:
            raise SceneError(f"Draw.shading: expected one of {SHADINGS}, got {self.shading!r}")
        if self.normal_matrix_override is not None:
            m = _floats(self.normal_matrix_override, "Draw.normal_matrix_override")
            if m.shape != (3, 3) or not np.all(np.isfinite(m)):
                raise SceneError(f"Draw.normal_matrix_override: expected a finite (3, 3) matrix, got {m.shape}")
            object.__setattr__(self, "normal_matrix_override", np.ascontiguousarray(m))
        if not isinstance(self.renormalize, (bool, np.bool_)):
            raise SceneError(f"Draw.renormalize: expected true or false, got {self.renormalize!r}")
        g = self.output_gamma
        if g is not None and (isinstance(g, bool) or not isinstance(g, (int, float, np.integer, np.floating))
                              or not 0 < g < float("inf")):
            raise SceneError(f"Draw.output_gamma: expected None or a positive number, got {g!r}")

    @property
    def shader_key(self) -> tuple:
        """``(shading, renormalize, output_gamma)``: which fragment shader the draw runs."""
        return self.shading, self.renormalize, self.output_gamma

    @property
    def seed_shader(self) -> bool:
        """The draw runs one of the seed's fragment shaders unchanged."""
        return self.renormalize and self.output_gamma is None

    def __repr__(self) -> str:
        m = self.mesh
        kind = "indexed" if m.is_indexed else "soup"
        variants = "".join([  # diagnose's mistakes, shown only when set
            f", normal_matrix_override={_short_matrix(self.normal_matrix_override)}"
            if self.normal_matrix_override is not None else "",
            "" if self.renormalize else ", renormalize=False",
            "" if self.output_gamma is None else f", output_gamma={_short(self.output_gamma)}"])
        return (f"Draw({kind} mesh of {m.vertex_count:,} vertices, {m.triangle_count:,} triangles, "
                f"model2world={_short_matrix(self.model2world)}, shading={self.shading!r}{variants})")

    def normal_matrix(self) -> np.ndarray:
        """``(3, 3) float32`` ``uNormalMatrix``: the override if given, else the normal matrix
        of ``model2world`` (raises if it is singular)."""
        if self.normal_matrix_override is not None:
            return self.normal_matrix_override
        try:
            return vmlib.normal_matrix(self.model2world)
        except SingularMatrixError as exc:
            raise SingularMatrixError(f"Draw.model2world has no normal matrix: {exc}") from None


def degrees_hint(name: str, radians: float) -> str | None:
    """What to say about an orbit angle of ``radians`` that is more than a full turn, else None.

    The camera's angles are radians, and a value beyond 2 pi (``phi = 30``) is almost
    always meant in degrees; the hint gives both readings.
    """
    if abs(radians) <= 2 * math.pi:
        return None
    return f"{name} = {radians:g} is in radians, and {radians:g} rad is {math.degrees(radians):,.1f} degrees, more than a full turn"


class AngleWarning(UserWarning):
    """An orbit camera angle that is implausible as radians (probably meant in degrees)."""


@dataclass(frozen=True)
class OrbitCamera:
    """The G.4 arc-ball: ``world2camera = T(0, 0, -radius) @ Rx(theta) @ Ry(phi)``.

    ``phi`` and ``theta`` are radians; one beyond a full turn (``|angle| > 2 pi``) gets an
    :class:`AngleWarning` saying what it would be in degrees.
    """

    phi: float = 0.0
    theta: float = 0.0
    radius: float = 10.0

    def __post_init__(self):
        for name in ("phi", "theta", "radius"):
            v = getattr(self, name)
            # finite as float32: the matrices are float32
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not abs(v) < 3.4e38:
                raise SceneError(f"OrbitCamera.{name} must be a finite number, got {v!r}")
        for name in ("phi", "theta"):
            hint = degrees_hint(name, float(getattr(self, name)))
            if hint:
                v = float(getattr(self, name))
                warnings.warn(f"OrbitCamera: {hint}; for {v:g} degrees pass np.radians({v:g}) = {math.radians(v):.6g}",
                              AngleWarning, stacklevel=3)

    def __repr__(self) -> str:
        return f"OrbitCamera(phi={_short(self.phi)}, theta={_short(self.theta)}, radius={_short(self.radius)})"

    @property
    def world2camera(self) -> np.ndarray:
        return (
            vmlib.make_translation((0.0, 0.0, -self.radius))
            @ vmlib.make_rotation_x(self.theta)
            @ vmlib.make_rotation_y(self.phi)
        )


@dataclass(frozen=True, eq=False)
class DirectionalLight:
    """Ambient + diffuse directional light, in world space.

    ``direction`` points *towards* the light and is normalised on construction, as the
    seed's caller does before ``glUniform3fv(2, ...)``; ``given_direction`` keeps it as
    given. ``normalize=False`` uploads it as given (a mistake :mod:`softraster.diagnose`
    renders).
    """

    direction: np.ndarray = (-1.0, 1.0, 0.5)
    diffuse: np.ndarray = (0.9, 0.9, 0.6)
    ambient: np.ndarray = (0.05, 0.05, 0.05)
    normalize: bool = True
    given_direction: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        d = _vec3(self.direction, "DirectionalLight.direction")
        if not np.any(d):
            raise SceneError("DirectionalLight.direction must not be the zero vector")
        if not isinstance(self.normalize, (bool, np.bool_)):
            raise SceneError(f"DirectionalLight.normalize: expected true or false, got {self.normalize!r}")
        object.__setattr__(self, "given_direction", d)
        object.__setattr__(self, "diffuse", _vec3(self.diffuse, "DirectionalLight.diffuse"))
        object.__setattr__(self, "ambient", _vec3(self.ambient, "DirectionalLight.ambient"))
        if not self.normalize:
            object.__setattr__(self, "direction", d)
            return
        # scale by a power of two first, in float64 (exact, so ordinary directions keep their
        # bits, and 2**149 for a subnormal float32 does not overflow), so that the float32
        # squared length neither overflows nor underflows
        scale = np.ldexp(1.0, -int(np.frexp(np.abs(d).max())[1]))
        object.__setattr__(self, "direction", vmlib.normalize((d.astype(np.float64) * scale).astype(F32)))

    def __repr__(self) -> str:
        return f"DirectionalLight({_short(self.direction)}, diffuse={_short(self.diffuse)}, ambient={_short(self.ambient)})"


@dataclass(frozen=True, eq=False)
class Scene:
    """Everything one frame needs.

    Parameters
    ----------
    draws : sequence of Draw
        Drawn in order (order breaks depth ties: the earlier primitive wins).
    width, height : int
        Framebuffer size in pixels.
    camera : OrbitCamera or (4, 4) array
        The world-to-camera transform, or a camera that makes one.
    projection : (4, 4) array or None
        ``None``: ``make_perspective_projection(60 deg, width/height, 0.1, 100)``.
    light : DirectionalLight
    clear_color : 3 floats, linear
        Encoded like any fragment (0.2 clears to sRGB 124).
    depth_test, cull_back_faces, srgb : bool
        ``GL_DEPTH_TEST`` (``GL_LESS``), ``GL_CULL_FACE`` (back, CCW front), ``GL_FRAMEBUFFER_SRGB``.
    """

    draws: tuple = ()
    width: int = 1280
    height: int = 720
    camera: object = field(default_factory=OrbitCamera)
    projection: np.ndarray | None = None
    light: DirectionalLight = field(default_factory=DirectionalLight)
    clear_color: np.ndarray = (0.2, 0.2, 0.2)
    depth_test: bool = True
    cull_back_faces: bool = True
    srgb: bool = True

    def __post_init__(self):
        try:
            draws = (self.draws,) if isinstance(self.draws, Draw) else tuple(self.draws)
        except TypeError:
            raise SceneError(f"Scene.draws: expected a sequence of Draw, got {self.draws!r}") from None
        for i, d in enumerate(draws):
            if not isinstance(d, Draw):
                raise SceneError(f"Scene.draws[{i}]: expected a Draw, got {type(d).__name__}")
        object.__setattr__(self, "draws", draws)
        triangles = self.triangle_count
        if triangles >= SEQ_LIMIT:  # the depth buffer's key numbers every triangle in 40 bits
            raise LimitError(f"Scene: {triangles:,} triangles in all draws, more than the {SEQ_LIMIT - 1:,} a frame can number")
        for name in ("width", "height"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 1 <= v <= MAX_SIDE:
                raise SceneError(f"Scene.{name}: expected an integer in 1..{MAX_SIDE}, got {v!r}")
        if self.width * self.height > MAX_PIXELS:
            raise SceneError(
                f"Scene: {self.width} x {self.height} is {self.width * self.height:,} pixels, "
                f"more than the {MAX_PIXELS:,} this renderer accepts"
            )
        if not isinstance(self.camera, OrbitCamera):
            object.__setattr__(self, "camera", _matrix44(self.camera, "Scene.camera"))
        if self.projection is not None:
            object.__setattr__(self, "projection", _matrix44(self.projection, "Scene.projection"))
        if not isinstance(self.light, DirectionalLight):
            raise SceneError(f"Scene.light: expected a DirectionalLight, got {type(self.light).__name__}")
        object.__setattr__(self, "clear_color", _vec3(self.clear_color, "Scene.clear_color"))
        for name in ("depth_test", "cull_back_faces", "srgb"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise SceneError(f"Scene.{name}: expected true or false, got {getattr(self, name)!r}")

    @property
    def triangle_count(self) -> int:
        """Triangles submitted in all draws (a mesh drawn twice counts twice)."""
        return sum(d.mesh.triangle_count for d in self.draws)

    @property
    def world2camera(self) -> np.ndarray:
        """``(4, 4) float32``."""
        return self.camera.world2camera if isinstance(self.camera, OrbitCamera) else self.camera

    @property
    def projection_matrix(self) -> np.ndarray:
        """``(4, 4) float32``: the given projection or the exercise's default."""
        if self.projection is not None:
            return self.projection
        return vmlib.make_perspective_projection(np.radians(60.0), self.width / self.height, 0.1, 100.0)

    def uniforms(self, draw: Draw) -> tuple[np.ndarray, np.ndarray]:
        """``(uProjCameraWorld (4, 4), uNormalMatrix (3, 3))`` for one draw, float32, row-major."""
        proj_camera_world = self.projection_matrix @ self.world2camera @ draw.model2world
        return proj_camera_world.astype(F32), draw.normal_matrix()

    def __repr__(self) -> str:
        """Sizes and key values, never arrays: short enough to read in a test failure."""
        meshes = len({id(d.mesh) for d in self.draws})
        shadings = ", ".join(f"{sum(d.shading == s for d in self.draws)} {s}" for s in SHADINGS
                             if any(d.shading == s for d in self.draws))
        triangles = self.triangle_count
        draws = plural(len(self.draws), "draw") + (f" ({shadings})" if shadings else "")
        camera = repr(self.camera) if isinstance(self.camera, OrbitCamera) else f"matrix {_short_matrix(self.camera)}"
        projection = "default" if self.projection is None else _short_matrix(self.projection)
        state = ", ".join(("" if getattr(self, k) else "no ") + what for k, what in
                          (("depth_test", "depth test"), ("cull_back_faces", "culling"), ("srgb", "sRGB")))
        return (f"Scene({self.width}x{self.height}, {draws} of {meshes} mesh{'es' if meshes != 1 else ''}, "
                f"{triangles:,} triangles, camera={camera}, projection={projection}, light={self.light!r}, "
                f"clear={_short(self.clear_color)}, {state})")

    def replace(self, **changes) -> "Scene":
        """A copy with some fields changed (validated again)."""
        fields = {k: getattr(self, k) for k in self.__dataclass_fields__}
        fields.update(changes)
        return Scene(**fields)
