'''Scene files: a ``Scene`` written down in TOML.

``load_scene_file("scenes/cylinder-and-armadillo.toml") -> Scene``. Every table is optional
except that a ``[[draw]]`` needs a ``[[mesh]]`` to name; what a table leaves out takes the
exercise's program setup (``docs/SCENES.md``), as ``Scene``'s defaults do.

A complete example (every key, most at their default)::

    [scene]
    width = 1280                     # pixels, integers 1..16384
    height = 720
    clear_color = [0.2, 0.2, 0.2]    # linear RGB (encoded like any fragment)
    depth_test = true                # GL_DEPTH_TEST with GL_LESS
    cull_back_faces = true           # GL_CULL_FACE, back faces, CCW is front
    srgb = true                      # GL_FRAMEBUFFER_SRGB

    [camera]                         # the orbit camera: T(0,0,-radius) @ Rx(theta) @ Ry(phi)
    phi = 0.0                        # radians; or phi_degrees = 0
    theta = 0.2                      # radians; or theta_degrees = 11.46
    radius = 3.0
    # or instead: matrix = [[1,0,0,0], [0,1,0,0], [0,0,1,-10], [0,0,0,1]]  (world2camera)

    [projection]                     # make_perspective_projection(fov, width/height, near, far)
    fov_y_degrees = 60.0
    near = 0.1
    far = 100.0
    # or instead: matrix = [[...], [...], [...], [...]]  (4 rows of 4)

    [light]                          # world space
    direction = [-1.0, 1.0, 0.5]     # towards the light; normalised on loading
    diffuse = [0.9, 0.9, 0.6]
    ambient = 0.05                   # a number (grey) or [r, g, b]

    [[mesh]]
    name = "armadillo"
    asset = "Armadillo.comp3811bin"  # a file in softraster's assets folder
    indexed = true                   # draw indexed (default) or as the course loader's soup

    [[mesh]]
    name = "bunny"
    path = "../data/bunny.ply"        # .comp3811bin or .ply, relative to THIS file's folder
    center = true                    # .ply only: centre the bounding box on the origin,
    scale_to = 2.0                   #   scale so its largest extent is 2,
    rotate_degrees = [0, 180, 0]     #   rotate about x, then y, then z,
    normals = "area"                 #   "area" (recomputed) or "file" (default: file's if any)
    color = [0.8, 0.5, 0.3]          # any file mesh: replace the vertex colours

    [[mesh]]
    name = "cylinder"
    cylinder = { capped = true, subdivs = 128, color = [0.4, 0.4, 0.4], pre_transform = [
        { scale = [8, 2, 2] }, { rotate_z = 90 } ] }   # make_cylinder(...); defaults True, 16, white, identity; subdivs 3..65536

    [[draw]]
    mesh = "cylinder"
    shading = "lit"                  # "lit" (default.frag) or "normals" (the debug shader)
    transform = [{ rotate_y = 30 }, { scale = 0.5 }, { translate = [3, 0, 0] }]

    [[draw]]
    mesh = "armadillo"
    shading = "normals"
    transform = [[1, 0, 0, -3], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]   # model2world as a matrix
    grid = { count = [3, 1, 2], spacing = [2.5, 0, 2.5] }  # 3 x 1 x 2 copies, centred on the transform

The rules
---------
* **Matrices** are written as 4 rows of 4 numbers, ``m[row][column]``, acting on column
  vectors (vmlib's layout: a translation sits in the last column). They are rounded to
  float32, as vmlib's are.
* **Transform steps** (``transform``, ``pre_transform``) are a list of one-key tables, each
  one of ``rotate_x``, ``rotate_y``, ``rotate_z`` (degrees, right-handed, vmlib's
  ``make_rotation_*`` of ``radians(degrees)``), ``scale`` (a number or ``[sx, sy, sz]``),
  ``translate`` (``[x, y, z]``) or ``matrix`` (4 x 4). The steps apply to the object **in
  list order**: the first step acts first, so ``[A, B, C]`` gives ``model2world = C @ B @ A``,
  multiplied in float32 left to right as written (``(C @ B) @ A``), as the C++ ``C * B * A``
  would be. An empty list is the identity; ``transform`` may also be a single 4 x 4 matrix.
* **grid** (in a ``[[draw]]``, optional) repeats the draw ``count = [nx, ny, nz]`` times with
  ``spacing = [sx, sy, sz]``: copy ``(i, j, k)`` gets ``model2world = T(offset) @ transform``
  with ``offset = ((i - (nx-1)/2) sx, (j - (ny-1)/2) sy, (k - (nz-1)/2) sz)``, in the order
  y outermost, then z, then x (x varies fastest). Figure 4's roll is
  ``grid = { count = [20, 1, 20], spacing = [2.5, 0, 2.5] }``.
* **Paths** (``path``) are relative to the folder holding the TOML file; ``~`` is expanded.
  ``asset`` names a file in the package's ``assets`` folder. A ``.comp3811bin`` is read by
  :func:`~softraster.formats.comp3811bin.load_comp3811bin`; a ``.ply`` by
  :func:`~softraster.formats.convert.convert_ply` (the converter's steps, without the cache
  reordering), then drawn indexed or as its soup. Each ``[[mesh]]`` is loaded once however
  many draws use it.
* **Draws** are drawn in file order (order breaks depth ties: the earlier one wins).
* The orbit camera takes ``phi``/``theta`` in radians *or* ``phi_degrees``/``theta_degrees``;
  a radian value beyond a full turn (``phi = 30``) is an error that says what it would be in
  degrees (write ``phi_degrees = 30``). A table with ``matrix`` takes no other key. The same holds for ``[projection]``. Without a
  ``[projection]`` table (or without ``matrix`` in it) the aspect ratio is ``width/height`` of
  the final size, so ``load_scene_file(..., width=, height=)`` keeps the picture undistorted.

Errors
------
Every mistake raises :class:`~softraster.errors.SceneError` (a ``ValueError``) naming the
file, the line, the table and the key, e.g.::

    scene.toml:12: [[draw]] #2: unknown key 'shadng' (did you mean 'shading'?)
    scene.toml:7: [[mesh]] #1 'bunny': path: file not found: /home/me/scenes/bunny.ply

``[[draw]] #2`` is the second ``[[draw]]`` table, counting from 1. ``tomllib`` reports no
positions for the values it parses, so the line is **found by scanning the text**: the line
of the table's header (the n-th ``[[draw]]``), then the first line after it that assigns the
key (``key =``, also inside an inline table or as a dotted key). That is exact for files
written one key per line as above; for unusual layouts (a key written twice in one table's
inline tables, tables defined with dotted keys at the top level) it may point at the header or
an earlier line of the same table. TOML syntax errors keep ``tomllib``'s own line and column.
'''

from __future__ import annotations

import difflib
import functools
import math
import operator
import os
import re
import tomllib
import warnings
from pathlib import Path

import numpy as np

from . import vmlib
from .errors import MeshFormatError, PathError, SceneError
from .fileio import check_path, open_input
from .mesh import MAX_CYLINDER_SUBDIVS, SimpleMeshData, make_cylinder, to_indexed, to_soup
from .scene import MAX_SIDE, SHADINGS, AngleWarning, DirectionalLight, Draw, OrbitCamera, Scene, degrees_hint

F32 = np.float32

MODES = ("indexed", "soup")
MESH_SUFFIXES = (".comp3811bin", ".ply")
STEP_KINDS = ("rotate_x", "rotate_y", "rotate_z", "scale", "translate", "matrix")
#: At most this many draws in a scene file after ``grid`` expansion (a typo such as
#: ``count = [2000, 1, 2000]`` should fail at once, not after building millions of draws).
MAX_DRAWS = 100_000

_TOP_KEYS = ("scene", "camera", "projection", "light", "mesh", "draw")
_SCENE_KEYS = ("width", "height", "clear_color", "depth_test", "cull_back_faces", "srgb")
_CAMERA_KEYS = ("phi", "theta", "phi_degrees", "theta_degrees", "radius", "matrix")
_PROJECTION_KEYS = ("fov_y_degrees", "near", "far", "matrix")
_LIGHT_KEYS = ("direction", "diffuse", "ambient")
_MESH_KEYS = ("name", "path", "asset", "cylinder", "indexed", "color", "center", "scale_to", "rotate_degrees", "normals")
_PLY_ONLY_KEYS = ("center", "scale_to", "rotate_degrees", "normals")
_CYLINDER_KEYS = ("capped", "subdivs", "color", "pre_transform")
_DRAW_KEYS = ("mesh", "shading", "transform", "grid")
_GRID_KEYS = ("count", "spacing")
_NORMAL_MODES = ("area", "file")
_TABLE_KEYS = {"scene": _SCENE_KEYS, "camera": _CAMERA_KEYS, "projection": _PROJECTION_KEYS, "light": _LIGHT_KEYS,
               "mesh": _MESH_KEYS, "draw": _DRAW_KEYS}  # fmt: skip


# ---- where in the text is it? ------------------------------------------------------------

# one pass, no nested repetition over the same characters (a line of 100,000 spaces after
# "[a" must cost 100,000 steps, not their square); the name and what follows are checked below
_HEADER = re.compile(r"""^\s*(\[\[?)([^\[\]]*)\]\]?(.*)$""")
_NAME_START = re.compile(r"""\s*[A-Za-z_"']""")


def _header(line: str) -> tuple[str, bool] | None:
    """``(dotted name without quotes or spaces, is_array)`` if ``line`` is a table header."""
    m = _HEADER.match(line)
    if not m or not _NAME_START.match(m.group(2)):
        return None
    rest = m.group(3).lstrip()
    if rest and not rest.startswith("#"):
        return None
    return re.sub(r"""["'\s]""", "", m.group(2)), m.group(1) == "[["


class _Source:
    """The TOML text, scanned for table headers, to turn a key path into a line number."""

    def __init__(self, text: str):
        self.lines = text.splitlines()
        self.headers = []  # (line number, dotted name without quotes or spaces, is_array)
        for no, line in enumerate(self.lines, 1):
            header = _header(line)
            if header:
                self.headers.append((no,) + header)

    def section(self, table: str, index: int | None) -> tuple[int, int, int] | None:
        """``(header line, first line, last line)`` of ``[table]`` / the ``index``-th ``[[table]]``."""
        hits = [(k, no) for k, (no, name, arr) in enumerate(self.headers) if name == table and arr == (index is not None)]
        pick = index or 0
        if pick >= len(hits):
            return None
        k, no = hits[pick]
        end = len(self.lines)
        for no2, name2, _ in self.headers[k + 1 :]:
            if not name2.startswith(table + "."):  # [mesh.cylinder] still belongs to the [[mesh]] above
                end = no2 - 1
                break
        return no, no, end

    def line(self, table: str | None, index: int | None, keys=()) -> int | None:
        """Best guess at the line defining ``keys`` (a path) inside the table; see the module docs."""
        keys = [k for k in keys if isinstance(k, str)]
        sec = self.section(table, index) if table else None
        if sec is None:  # no header: dotted keys or an inline table at the top level
            start, first, last = None, 1, len(self.lines)
            if table:
                keys = [table] + keys
        else:
            start, first, last = sec
        found = start
        pos = first
        for key in keys:
            pat = re.compile(r"""(?:^|[\s{,.\[])["']?""" + re.escape(key) + r"""["']?\s*[=.\]]""")
            for no in range(pos, last + 1):
                text = self.lines[no - 1]
                if no == start and key != table:
                    continue  # the header line itself names the table, not the key
                if pat.search(text.split("#", 1)[0] if '"' not in text and "'" not in text else text):
                    found, pos = no, no
                    break
            else:
                break
        return found


class _Where:
    """One table of the file (``[camera]``, ``[[draw]] #2``) for messages."""

    def __init__(self, file: str, src: _Source, table: str | None, index: int | None = None, label: str | None = None):
        self.file, self.src, self.table, self.index = file, src, table, index
        if label is None:
            label = "top level" if table is None else (f"[[{table}]] #{index + 1}" if index is not None else f"[{table}]")
        self.label = label

    def error(self, keys, message: str, show=None) -> SceneError:
        """A ``SceneError`` at the line of ``keys``; the message names ``show`` (default ``keys``)."""
        keys = tuple(keys)
        no = self.src.line(self.table, self.index, keys)
        at = f"{self.file}:{no}" if no else self.file
        path = _key_path(keys if show is None else show)
        return SceneError(f"{at}: {self.label}: {path + ': ' if path else ''}{message}")


def _key_path(keys) -> str:
    out = ""
    for k in keys:
        out += f"[{k}]" if isinstance(k, int) else (f".{k}" if out else k)
    return out


def _describe(value) -> str:
    kinds = {bool: "a boolean", int: "an integer", float: "a float", str: "a string", list: "an array", dict: "a table"}
    kind = next((v for t, v in kinds.items() if type(value) is t), f"a {type(value).__name__}")
    text = repr(value) if isinstance(value, str) else ("true" if value is True else "false" if value is False else str(value))
    if len(text) > 60:
        text = text[:57] + "..."
    return f"{text} ({kind})"


def _check_keys(where: _Where, table: dict, allowed, prefix=()) -> None:
    for key in table:
        if key not in allowed:
            close = difflib.get_close_matches(key, allowed, n=1, cutoff=0.6)
            hint = f" (did you mean '{close[0]}'?)" if close else f" (expected one of: {', '.join(allowed)})"
            raise where.error(prefix + (key,), f"unknown key '{key}'{hint}", show=prefix)


# ---- values ------------------------------------------------------------------------------


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _number(where, keys, v, positive=False) -> float:
    if not _is_number(v) or not math.isfinite(v):
        raise where.error(keys, f"expected a finite number, got {_describe(v)}")
    if positive and not v > 0:
        raise where.error(keys, f"expected a number > 0, got {_describe(v)}")
    return float(v)


def _integer(where, keys, v, lo, hi=None) -> int:
    if not isinstance(v, int) or isinstance(v, bool) or v < lo or (hi is not None and v > hi):
        rng = f"in {lo}..{hi}" if hi is not None else f">= {lo}"
        raise where.error(keys, f"expected an integer {rng}, got {_describe(v)}")
    return v


def _boolean(where, keys, v) -> bool:
    if not isinstance(v, bool):
        raise where.error(keys, f"expected true or false, got {_describe(v)}")
    return v


def _string(where, keys, v, choices=None) -> str:
    if not isinstance(v, str):
        raise where.error(keys, f"expected a string, got {_describe(v)}")
    if choices is not None and v not in choices:
        close = difflib.get_close_matches(v, choices, n=1, cutoff=0.6)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise where.error(keys, f"expected one of {', '.join(map(repr, choices))}, got {v!r}{hint}")
    return v


def _vec3(where, keys, v) -> tuple[float, float, float]:
    if not isinstance(v, list) or len(v) != 3 or not all(_is_number(x) and math.isfinite(x) for x in v):
        raise where.error(keys, f"expected 3 finite numbers [x, y, z], got {_describe(v)}")
    return tuple(float(x) for x in v)


def _grey_or_vec3(where, keys, v) -> tuple[float, float, float]:
    if _is_number(v):
        x = _number(where, keys, v)
        return (x, x, x)
    return _vec3(where, keys, v)


def _is_matrix_like(v) -> bool:
    return isinstance(v, list) and len(v) > 0 and all(isinstance(r, list) for r in v)


def _matrix(where, keys, v) -> np.ndarray:
    ok = (
        isinstance(v, list)
        and len(v) == 4
        and all(isinstance(r, list) and len(r) == 4 and all(_is_number(x) and math.isfinite(x) for x in r) for r in v)
    )
    if not ok:
        raise where.error(keys, f"expected a 4 x 4 matrix (4 rows of 4 finite numbers), got {_describe(v)}")
    return np.array(v, dtype=F32)


def _table(where, keys, v) -> dict:
    if not isinstance(v, dict):
        raise where.error(keys, f"expected a table, got {_describe(v)}")
    return v


def _step_matrix(where, keys, step) -> np.ndarray:
    if not isinstance(step, dict):
        raise where.error(keys, f"expected a one-key table such as {{ rotate_y = 30 }}, got {_describe(step)}")
    if len(step) != 1:
        raise where.error(keys, f"a step has exactly one key ({', '.join(STEP_KINDS)}), got {len(step)}: {', '.join(step) or 'none'}")
    (kind, value), = step.items()
    _check_keys(where, step, STEP_KINDS, tuple(keys))
    k = tuple(keys) + (kind,)
    if kind.startswith("rotate_"):
        angle = np.radians(_number(where, k, value))
        return {"rotate_x": vmlib.make_rotation_x, "rotate_y": vmlib.make_rotation_y, "rotate_z": vmlib.make_rotation_z}[kind](angle)
    if kind == "scale":
        return vmlib.make_scaling(*_grey_or_vec3(where, k, value))
    if kind == "translate":
        return vmlib.make_translation(_vec3(where, k, value))
    return _matrix(where, k, value)


def _transform(where, keys, v) -> np.ndarray:
    """A list of steps, or one 4 x 4 matrix -> ``(4, 4) float32`` (see the module docs)."""
    keys = tuple(keys)
    if not isinstance(v, list):
        raise where.error(keys, f"expected a list of steps like [{{ rotate_y = 30 }}, {{ translate = [0, 1, 0] }}] or a 4 x 4 matrix, got {_describe(v)}")
    if _is_matrix_like(v):
        return _matrix(where, keys, v)
    mats = [_step_matrix(where, keys + (i,), step) for i, step in enumerate(v)]
    if not mats:
        return vmlib.identity()
    # [A, B, C] -> (C @ B) @ A: the product as written, last step leftmost, evaluated left to right
    return functools.reduce(operator.matmul, reversed(mats)).astype(F32)


# ---- tables ------------------------------------------------------------------------------


def _scene_table(where, t: dict) -> dict:
    _check_keys(where, t, _SCENE_KEYS)
    out = {}
    for key in ("width", "height"):
        if key in t:
            out[key] = _integer(where, (key,), t[key], 1, MAX_SIDE)
    if "clear_color" in t:
        out["clear_color"] = _vec3(where, ("clear_color",), t["clear_color"])
    for key in ("depth_test", "cull_back_faces", "srgb"):
        if key in t:
            out[key] = _boolean(where, (key,), t[key])
    return out


def _matrix_alone(where, t: dict, message: str) -> np.ndarray:
    """A table given as ``matrix = [[...]]`` must hold nothing else; ``message`` says why."""
    others = [k for k in t if k != "matrix"]
    if others:
        raise where.error((others[0],), message)
    return _matrix(where, ("matrix",), t["matrix"])


def _angle_key(where, t: dict, name: str) -> str | None:
    """Which key of table ``t`` gives orbit angle ``name``: ``name`` (radians), ``name_degrees``,
    or None (neither); both is an error. (Scene files' rule, which batch manifests follow.)"""
    if name in t and f"{name}_degrees" in t:
        raise where.error((f"{name}_degrees",), f"give '{name}' (radians) or '{name}_degrees', not both")
    return name if name in t else f"{name}_degrees" if f"{name}_degrees" in t else None


def _camera_table(where, t: dict):
    _check_keys(where, t, _CAMERA_KEYS)
    if "matrix" in t:
        return _matrix_alone(where, t, "a camera given as 'matrix' (world2camera) takes no orbit keys")
    angles = {}
    for name in ("phi", "theta"):
        key = _angle_key(where, t, name)
        if key == name:
            angles[name] = _number(where, (name,), t[name])
            hint = degrees_hint(name, angles[name])
            if hint:
                raise where.error((name,), f"{hint}; for {t[name]} degrees write {name}_degrees = {t[name]}", show=())
        elif key is not None:
            angles[name] = float(np.radians(_number(where, (key,), t[key])))
    radius = _number(where, ("radius",), t["radius"]) if "radius" in t else 10.0
    with warnings.catch_warnings():  # radians were checked above; degrees beyond a turn are as written
        warnings.simplefilter("ignore", AngleWarning)
        return OrbitCamera(angles.get("phi", 0.0), angles.get("theta", 0.0), radius)


def _projection_table(where, t: dict, width: int, height: int):
    _check_keys(where, t, _PROJECTION_KEYS)
    if "matrix" in t:
        return _matrix_alone(where, t, "a projection given as 'matrix' takes no fov_y_degrees, near or far")
    if not t:
        return None
    fov = _number(where, ("fov_y_degrees",), t.get("fov_y_degrees", 60.0))
    near = _number(where, ("near",), t.get("near", 0.1))
    far = _number(where, ("far",), t.get("far", 100.0))
    if not 0 < fov < 180:
        raise where.error(("fov_y_degrees",), f"expected a field of view in (0, 180) degrees, got {_describe(t['fov_y_degrees'])}")
    if not 0 < near < far:
        key = "near" if not near > 0 or "far" not in t else "far"
        raise where.error((key,), f"need 0 < near < far, got near = {near:g}, far = {far:g}")
    return vmlib.make_perspective_projection(np.radians(fov), width / height, near, far)


def _light_table(where, t: dict) -> DirectionalLight:
    _check_keys(where, t, _LIGHT_KEYS)
    d = DirectionalLight()
    direction = _vec3(where, ("direction",), t["direction"]) if "direction" in t else d.direction
    if not np.any(direction):
        raise where.error(("direction",), "the light direction must not be [0, 0, 0]")
    diffuse = _vec3(where, ("diffuse",), t["diffuse"]) if "diffuse" in t else d.diffuse
    ambient = _grey_or_vec3(where, ("ambient",), t["ambient"]) if "ambient" in t else d.ambient
    return DirectionalLight(direction, diffuse, ambient)


def _load_mesh(where, t: dict, base: Path, mode: str | None) -> SimpleMeshData:
    sources = [k for k in t if k in ("path", "asset", "cylinder")]  # in file order
    if len(sources) != 1:
        if not sources:
            raise where.error((), "a [[mesh]] needs one of 'path', 'asset' or 'cylinder'")
        raise where.error((sources[1],), f"give one of 'path', 'asset' or 'cylinder', not {' and '.join(sources)}")
    source = sources[0]
    indexed = _boolean(where, ("indexed",), t["indexed"]) if "indexed" in t else True
    if mode is not None:
        indexed = mode == "indexed"

    if source == "cylinder":
        for key in ("color",) + _PLY_ONLY_KEYS:
            if key in t:
                raise where.error((key,), f"'{key}' does not apply to a cylinder" + (" (use cylinder.color)" if key == "color" else ""))
        c = _table(where, ("cylinder",), t["cylinder"])
        _check_keys(where, c, _CYLINDER_KEYS, ("cylinder",))
        capped = _boolean(where, ("cylinder", "capped"), c["capped"]) if "capped" in c else True
        subdivs = _integer(where, ("cylinder", "subdivs"), c["subdivs"], 3, MAX_CYLINDER_SUBDIVS) if "subdivs" in c else 16
        color = _vec3(where, ("cylinder", "color"), c["color"]) if "color" in c else (1.0, 1.0, 1.0)
        pre = _transform(where, ("cylinder", "pre_transform"), c["pre_transform"]) if "pre_transform" in c else None
        try:
            mesh = make_cylinder(capped, subdivs, color, pre)
        except ValueError as exc:  # a singular pre_transform has no normal matrix
            raise where.error(("cylinder", "pre_transform"), str(exc).splitlines()[0].rstrip(":")) from None
        return to_indexed(mesh) if indexed else mesh

    name = _string(where, (source,), t[source])
    if source == "asset":
        from .assets import assets_dir

        try:
            file = assets_dir() / name
        except FileNotFoundError as exc:
            raise where.error((source,), str(exc)) from None
    else:
        try:
            file = check_path(name, "path").expanduser()
        except PathError as exc:
            raise where.error((source,), str(exc).removeprefix("path: ")) from None
        except RuntimeError:  # pathlib: "Could not determine home directory"
            raise where.error((source,), f"{name!r}: cannot expand '~': no such user or no home folder") from None
        if not file.is_absolute():
            file = base / file
    suffix = file.suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise where.error((source,), f"unknown mesh format {file.suffix or '(no suffix)'!r} of {name!r}; expected {' or '.join(MESH_SUFFIXES)}")
    if not os.path.lexists(file):  # anything else (a FIFO, a folder) is the loader's to refuse
        raise where.error((source,), f"file not found: {file}")
    ply_keys = [k for k in _PLY_ONLY_KEYS if k in t]
    if ply_keys and suffix != ".ply":
        raise where.error((ply_keys[0],), f"'{ply_keys[0]}' applies only to .ply meshes ({file.name} is {suffix})")
    color = _vec3(where, ("color",), t["color"]) if "color" in t else None

    try:
        if suffix == ".comp3811bin":
            from .formats.comp3811bin import load_comp3811bin

            mesh = load_comp3811bin(file, indexed=indexed)
            if color is not None:
                mesh = SimpleMeshData(mesh.positions, np.broadcast_to(np.asarray(color, F32), mesh.positions.shape), mesh.normals, mesh.indices)
        else:
            from .formats.convert import ConvertOptions, convert_ply

            options = ConvertOptions(
                center=_boolean(where, ("center",), t["center"]) if "center" in t else False,
                scale_to=_number(where, ("scale_to",), t["scale_to"], positive=True) if "scale_to" in t else None,
                rotate_deg=_vec3(where, ("rotate_degrees",), t["rotate_degrees"]) if "rotate_degrees" in t else (0.0, 0.0, 0.0),
                color=color,
                normals=_string(where, ("normals",), t["normals"], _NORMAL_MODES) if "normals" in t else None,
            )
            mesh, _report = convert_ply(file, options)
            if not indexed:
                mesh = to_soup(mesh)
    except SceneError:
        raise
    except (MeshFormatError, OSError, ValueError) as exc:
        raise where.error((source,), f"cannot load {file}: {exc}") from None
    return mesh


def _grid(where, t) -> list[np.ndarray]:
    """The translations of a draw's ``grid``, in draw order (y outermost, then z, then x)."""
    g = _table(where, ("grid",), t)
    _check_keys(where, g, _GRID_KEYS, ("grid",))
    if "count" not in g:
        raise where.error(("grid",), "a grid needs 'count = [nx, ny, nz]'")
    count = g["count"]
    if not isinstance(count, list) or len(count) != 3:
        raise where.error(("grid", "count"), f"expected 3 integers [nx, ny, nz], got {_describe(count)}")
    n = [_integer(where, ("grid", "count"), c, 1, MAX_DRAWS) for c in count]
    if n[0] * n[1] * n[2] > MAX_DRAWS:
        raise where.error(("grid", "count"), f"{n[0]} x {n[1]} x {n[2]} copies is more than {MAX_DRAWS:,} draws")
    spacing = _vec3(where, ("grid", "spacing"), g["spacing"]) if "spacing" in g else (1.0, 1.0, 1.0)
    offsets = [(np.arange(k) - (k - 1) / 2) * s for k, s in zip(n, spacing)]
    return [vmlib.make_translation((x, y, z)) for y in offsets[1] for z in offsets[2] for x in offsets[0]]


def _array_of_tables(where: _Where, doc: dict, key: str) -> list:
    v = doc.get(key, [])
    if isinstance(v, dict):
        raise where.error((key,), f"write [[{key}]] (an array of tables, one per {key}), not [{key}]")
    if not isinstance(v, list) or not all(isinstance(x, dict) for x in v):
        raise where.error((key,), f"expected [[{key}]] tables, got {_describe(v)}")
    return v


# ---- the entry points --------------------------------------------------------------------


def load_scene_file(path, *, width: int | None = None, height: int | None = None, mode: str | None = None) -> Scene:
    """Read a TOML scene file (the schema is in this module's docstring).

    Parameters
    ----------
    path : str or os.PathLike
        The ``.toml`` file; mesh ``path`` values are relative to its folder.
    width, height : int or None
        Override ``[scene] width / height`` (the projection's aspect follows, unless it is
        given as a matrix).
    mode : {"indexed", "soup"} or None
        Override every mesh's ``indexed`` key.

    Raises
    ------
    SceneError
        Invalid TOML, an unknown key, a value of the wrong type or range, a missing or
        malformed mesh file, an unknown mesh name; the message names file, line, table and key.
    PathError
        The scene file is not a regular file (a FIFO, a folder) or a path no file can have.
    OSError
        The scene file itself cannot be read (``FileNotFoundError`` if it does not exist).
    """
    path = Path(path)
    text = _read_toml_text(path, "scene file")
    return parse_scene(text, path.parent, str(path), width=width, height=height, mode=mode)


def _read_toml_text(path: Path, kind: str) -> str:
    """The UTF-8 text of a TOML file; errors say it is a ``kind`` (a scene file, a manifest)."""
    try:
        with open_input(path, kind) as f:
            raw = f.read()
    except FileNotFoundError:
        raise FileNotFoundError(f"{kind} not found: {path}") from None
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SceneError(f"{path}: not a UTF-8 text file (byte {exc.start}): a {kind} is TOML") from None


def _parse_toml(text: str, name: str) -> dict:
    """``tomllib.loads``, with a syntax error as ``SceneError`` at ``name:line:column``."""
    try:
        return tomllib.loads(text)
    except RecursionError:  # tomllib parses nested arrays and inline tables recursively
        raise SceneError(f"{name}: invalid TOML: arrays or inline tables nested too deeply for the parser") from None
    except tomllib.TOMLDecodeError as exc:
        m = re.search(r"\(at line (\d+), column (\d+)\)", str(exc))
        msg = re.sub(r"\s*\(at line \d+, column \d+\)", "", str(exc))
        at = f"{name}:{m.group(1)}:{m.group(2)}" if m else name
        raise SceneError(f"{at}: invalid TOML: {msg}") from None


def parse_scene(text: str, base_dir=".", name: str = "<scene>", *, width=None, height=None, mode=None) -> Scene:
    """:func:`load_scene_file` on TOML ``text``; mesh paths are relative to ``base_dir``,
    messages name the file ``name``."""
    if mode is not None and mode not in MODES:
        raise ValueError(f"mode: expected one of {', '.join(MODES)}, got {mode!r}")
    doc = _parse_toml(text, name)
    src = _Source(text)
    top = _Where(name, src, None)
    for key in doc:  # a misplaced key is more likely than a misspelt table
        owner = next((t for t, keys in _TABLE_KEYS.items() if key in keys), None)
        if key not in _TOP_KEYS and owner:
            table = f"[[{owner}]]" if owner in ("mesh", "draw") else f"[{owner}]"
            raise top.error((key,), f"unknown key '{key}' (it belongs in a {table} table)", show=())
    _check_keys(top, doc, _TOP_KEYS)

    tables = {}
    for key in ("scene", "camera", "projection", "light"):
        if key in doc:
            v = doc[key]
            if isinstance(v, list):
                raise top.error((key,), f"write [{key}] (one table), not [[{key}]]")
            tables[key] = _table(top, (key,), v)

    settings = _scene_table(_Where(name, src, "scene"), tables.get("scene", {}))
    if width is not None:
        settings["width"] = width
    if height is not None:
        settings["height"] = height
    w, h = settings.get("width", 1280), settings.get("height", 720)
    if isinstance(w, int) and isinstance(h, int) and w > 0 and h > 0:  # else Scene() says what is wrong
        settings["projection"] = _projection_table(_Where(name, src, "projection"), tables.get("projection", {}), w, h)
    if "camera" in tables:
        settings["camera"] = _camera_table(_Where(name, src, "camera"), tables["camera"])
    if "light" in tables:
        settings["light"] = _light_table(_Where(name, src, "light"), tables["light"])

    meshes: dict[str, SimpleMeshData] = {}
    mesh_tables = _array_of_tables(top, doc, "mesh")
    base = Path(base_dir)
    for i, t in enumerate(mesh_tables):
        where = _Where(name, src, "mesh", i)
        _check_keys(where, t, _MESH_KEYS)
        if "name" not in t:
            raise where.error((), "missing key 'name' (the name [[draw]] tables use)")
        mesh_name = _string(where, ("name",), t["name"])
        if mesh_name in meshes:
            raise where.error(("name",), f"mesh name {mesh_name!r} is already used by an earlier [[mesh]]")
        where.label += f" {mesh_name!r}"
        meshes[mesh_name] = _load_mesh(where, t, base, mode)

    draws = []
    for i, t in enumerate(_array_of_tables(top, doc, "draw")):
        where = _Where(name, src, "draw", i)
        _check_keys(where, t, _DRAW_KEYS)
        if "mesh" not in t:
            raise where.error((), "missing key 'mesh' (the name of a [[mesh]])")
        mesh_name = _string(where, ("mesh",), t["mesh"])
        if mesh_name not in meshes:
            close = difflib.get_close_matches(mesh_name, list(meshes), n=1, cutoff=0.6)
            hint = f" (did you mean {close[0]!r}?)" if close else (f"; defined: {', '.join(map(repr, meshes))}" if meshes else "; the file defines no [[mesh]]")
            raise where.error(("mesh",), f"unknown mesh {mesh_name!r}{hint}")
        shading = _string(where, ("shading",), t["shading"], SHADINGS) if "shading" in t else "lit"
        model2world = _transform(where, ("transform",), t["transform"]) if "transform" in t else vmlib.identity()
        copies = [model2world] if "grid" not in t else [offset @ model2world for offset in _grid(where, t["grid"])]
        if len(draws) + len(copies) > MAX_DRAWS:
            raise where.error(("grid",) if "grid" in t else (), f"the scene has more than {MAX_DRAWS:,} draws")
        try:
            draws.extend(Draw(meshes[mesh_name], m, shading) for m in copies)
            if copies:
                draws[-1].normal_matrix()  # a singular transform: say so here, with the line
        except ValueError as exc:
            first = str(exc).splitlines()[0].rstrip(":").removeprefix("invert: ")
            raise where.error(("transform",), f"the transform has no normal matrix: {first}") from None

    try:
        return Scene(draws, **settings)
    except SceneError as exc:  # width/height overrides out of range, too many pixels
        raise SceneError(f"{name}: {exc}") from None
