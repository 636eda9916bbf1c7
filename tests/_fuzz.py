"""Fuzz targets: every loader, and the scene parser, fed mutated and generated inputs.

Each target is ``(strategy, check)``: ``strategy`` draws one input (bytes, or a TOML text), and
``check(input, folder) -> str`` writes it into ``folder``, runs the loader and returns the
outcome: ``"valid"`` (the result passed the checks of what a valid result is) or the name of
the project's error it raised (a :class:`~softraster.errors.SoftrasterError`). Anything else
(another exception, a result that breaks the loader's promises, more than
:data:`SECONDS_PER_INPUT`) fails the input. ``tests/test_fuzz.py`` runs a short deterministic
sample of each in the normal test run and, with ``--fuzz-minutes N``, the long mode.

The inputs start from small valid files (``seed_*``) and are mutated the way a careless user
or an attacker would: bytes flipped, inserted, deleted or repeated, the file cut short, header
counts and PNG header fields replaced by interesting values (with the PNG checksums repaired so
that the decoder gets past them), text tokens swapped for hostile ones.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import signal
import struct
import warnings
import zlib
from pathlib import Path

import numpy as np
import plyfile
from hypothesis import strategies as st
from PIL import Image

from softraster.compare import load_image
from softraster.errors import SoftrasterError
from softraster.formats.comp3811bin import MAGIC, load_comp3811bin
from softraster.formats.ply import read_ply
from softraster.scene import Scene
from softraster.scenefile import load_scene_file

#: An input that takes longer than this fails (a hang, or cost out of proportion to its size).
SECONDS_PER_INPUT = 10.0

INTERESTING_U32 = [0, 1, 2, 3, 7, 255, 256, 65535, 65536, 2**24, 2**25, 2**25 + 1, 2**31 - 1, 2**31, 2**32 - 1]
HOSTILE_TOKENS = [b"-1", b"0", b"1", b"3", b"255", b"256", b"4294967296", b"9" * 30, b"-9" * 10, b"1e309", b"nan",
                  b"inf", b"-inf", b"0x10", b"3.5", b"", b"\x00", b"\xff\xfe", b"\xd9\xa8", b"list", b"uchar",
                  b"double", b"end_header", b"element", b"property", b"face", b"vertex", b"[" * 50, b"{a = " * 40,
                  b"\"", b"'", b"~nosuchuser/m.ply", b" " * 2000, b"#", b"\n", b"\r\n", b"="]  # fmt: skip


# ---- seeds -------------------------------------------------------------------------------


def _mesh(n_tri: int, seed: int):
    rng = np.random.default_rng(seed)
    v = max(3, n_tri + 2)
    return rng.normal(size=(v, 3)).astype(np.float32), rng.integers(0, v, size=(n_tri, 3)).astype(np.int32)


def seed_comp3811bin() -> list[bytes]:
    out = []
    for k, n in enumerate((0, 1, 4)):
        pos, tri = _mesh(n, k)
        v = len(pos)
        body = tri.astype("<u4").tobytes() + pos.tobytes() + np.abs(pos).astype("<f4").tobytes() + pos.tobytes()
        out.append(MAGIC + struct.pack("<II", v, tri.size) + body)
    return out


def _ply(pos, faces, text: bool, byte_order: str = "<", colors: bool = False) -> bytes:
    fields = [("x", "f4"), ("y", "f4"), ("z", "f4")] + ([("red", "u1"), ("green", "u1"), ("blue", "u1")] if colors else [])
    vertex = np.zeros(len(pos), dtype=fields)
    for k, name in enumerate("xyz"):
        vertex[name] = pos[:, k]
    face = np.empty(len(faces), dtype=[("vertex_indices", object)])
    face["vertex_indices"] = [np.asarray(f, np.int32) for f in faces]
    data = plyfile.PlyData([plyfile.PlyElement.describe(vertex, "vertex"), plyfile.PlyElement.describe(face, "face")],
                           text=text, byte_order=byte_order)  # fmt: skip
    buf = io.BytesIO()
    data.write(buf)
    return buf.getvalue()


def seed_ply(text: bool) -> list[bytes]:
    out = []
    for k, n in enumerate((1, 3)):
        pos, tri = _mesh(n, 10 + k)
        out.append(_ply(pos, tri, text, colors=bool(k)))
    pos, _ = _mesh(4, 20)
    out.append(_ply(pos, [[0, 1, 2, 3], [3, 2, 1]], text, byte_order="<" if text else ">"))
    return out


def seed_images() -> list[tuple[str, bytes]]:
    rng = np.random.default_rng(3)
    rgb = rng.integers(0, 256, size=(3, 4, 3), dtype=np.uint8)
    out = []
    for mode, arr in (("RGB", rgb), ("RGBA", np.dstack([rgb, rgb[:, :, :1]])), ("L", rgb[:, :, 0]),
                      ("P", rgb[:, :, 0] % 4), ("I;16", rgb[:, :, 0].astype(np.uint16) * 257)):  # fmt: skip
        im = Image.fromarray(arr) if mode != "P" else Image.fromarray(arr, mode="P")
        buf = io.BytesIO()
        im.save(buf, format="PNG")
        out.append((".png", buf.getvalue()))
    buf = io.BytesIO()
    np.save(buf, rgb)
    out.append((".npy", buf.getvalue()))
    return out


# ---- mutations ---------------------------------------------------------------------------


_OPS = ("flip", "insert", "delete", "truncate", "repeat", "u32", "token", "crc")


def _mutate(data: bytes, ops) -> bytes:
    b = bytearray(data)
    for op, pos, value in ops:
        n = len(b)
        p = pos % (n + 1)
        if op == "flip" and n:
            b[p % n] ^= (value[:1] or b"\x01")[0] or 1
        elif op == "insert":
            b[p:p] = value
        elif op == "delete":
            del b[p : p + 1 + len(value) * 8]
        elif op == "truncate":
            del b[p:]
        elif op == "repeat" and n:
            chunk = b[p : p + 1 + len(value) * 4]
            b[p:p] = chunk * (1 + (value[:1] or b"\x01")[0] % 64)
        elif op == "u32":
            at = 16 + 4 * (pos % 2) if b.startswith(MAGIC) and pos % 3 else p  # the counts, mostly
            b[at : at + 4] = struct.pack("<I", INTERESTING_U32[(value[:1] or b"\0")[0] % len(INTERESTING_U32)])
        elif op == "token":
            tokens = b.split(b" ") if b" " in b else [bytes(b)]
            k = pos % len(tokens)
            tokens[k] = HOSTILE_TOKENS[(value[:1] or b"\0")[0] % len(HOSTILE_TOKENS)]
            b = bytearray(b" ".join(tokens))
        elif op == "crc":
            b = bytearray(_ihdr(bytes(b), pos, value))
    return bytes(b)


def _ihdr(data: bytes, pos: int, value: bytes) -> bytes:
    """Set one PNG header field to an interesting value, then repair every chunk's CRC."""
    b = bytearray(data)
    if b[:8] == b"\x89PNG\r\n\x1a\n" and len(b) >= 29:
        field = pos % 5
        v = (value[:1] or b"\0")[0]
        if field < 2:  # width or height
            sizes = [0, 1, 2, 3, 1000, 10_000, 100_000, 2**31 - 1, 2**32 - 1]
            b[16 + 4 * field : 20 + 4 * field] = struct.pack(">I", sizes[v % len(sizes)])
        else:  # bit depth, colour type, interlace
            b[24 + field - 2] = [1, 2, 4, 8, 16, 0, 3, 6, 255][v % 9]
    return _repair_crcs(bytes(b))


def _repair_crcs(data: bytes) -> bytes:
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        return data
    out, i = bytearray(data[:8]), 8
    while i + 8 <= len(data):
        length = struct.unpack(">I", data[i : i + 4])[0]
        end = i + 12 + length
        if end > len(data):
            break
        kind_body = data[i + 4 : i + 8 + length]
        out += data[i : i + 8 + length] + struct.pack(">I", zlib.crc32(kind_body))
        i = end
    return bytes(out + data[i:])


def mutated(seeds: list[bytes]):
    ops = st.lists(st.tuples(st.sampled_from(_OPS), st.integers(0, 1 << 16), st.binary(max_size=12)), max_size=6)
    return st.builds(_mutate, st.sampled_from(seeds), ops)


# ---- generated scene files ---------------------------------------------------------------


_KEYS = ["scene", "camera", "projection", "light", "mesh", "draw", "width", "height", "clear_color", "depth_test",
         "cull_back_faces", "srgb", "phi", "theta", "phi_degrees", "theta_degrees", "radius", "matrix", "fov_y_degrees",
         "near", "far", "direction", "diffuse", "ambient", "name", "path", "asset", "cylinder", "indexed", "color",
         "center", "scale_to", "rotate_degrees", "normals", "capped", "subdivs", "pre_transform", "shading",
         "transform", "grid", "count", "spacing", "rotate_x", "rotate_y", "rotate_z", "scale", "translate", "normalize",
         "bogus"]  # fmt: skip
_PATHS = ["tiny.comp3811bin", "tiny.ply", "missing.ply", "fifo.ply", "~nosuchuser/m.ply", "~/nothere.ply", "a\x00b.ply",
          "x" * 300 + ".ply", "tiny.obj", "", ".", "/", "Armadillo.comp3811bin"]  # fmt: skip
_scalars = st.one_of(
    st.integers(-(2**64), 2**64), st.sampled_from([0, 1, 2, 3, 4, 16, 160, 90, 65536, 65537, 100_000, 16384, 16385]),
    st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([1e-45, 1e-39, 3e38, 1e300, -0.0, 0.5, 90.0]),
    st.booleans(), st.sampled_from(_PATHS + ["lit", "normals", "area", "file", "m", "c"]), st.text(max_size=8),
)
_values = st.recursive(_scalars, lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.sampled_from(_KEYS), inner, max_size=4),
                       max_leaves=10)  # fmt: skip
_mesh_table = st.fixed_dictionaries({"name": st.sampled_from(["m", "c", "x"])},
                                    optional={k: _values for k in ("path", "cylinder", "asset", "indexed", "color", "center",
                                                                   "scale_to", "rotate_degrees", "normals", "bogus")})  # fmt: skip
_draw_table = st.fixed_dictionaries({"mesh": st.sampled_from(["m", "c", "x", 3])},
                                    optional={k: _values for k in ("shading", "transform", "grid", "bogus")})  # fmt: skip
scene_documents = st.fixed_dictionaries({}, optional={
    "scene": st.dictionaries(st.sampled_from(_KEYS), _values, max_size=4),
    "camera": st.dictionaries(st.sampled_from(_KEYS), _values, max_size=3),
    "projection": st.dictionaries(st.sampled_from(_KEYS), _values, max_size=3),
    "light": st.dictionaries(st.sampled_from(_KEYS), _values, max_size=3),
    "mesh": st.lists(_mesh_table, max_size=3),
    "draw": st.lists(_draw_table, max_size=3),
    "bogus": _values,
})  # fmt: skip


def _inline(v) -> str:
    """A value as inline TOML."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a TOML basic string
    if isinstance(v, list):
        return "[" + ", ".join(_inline(x) for x in v) + "]"
    return "{" + ", ".join(f"{json.dumps(k)} = {_inline(x)}" for k, x in v.items()) + "}"


def to_toml(doc: dict) -> str:
    """``doc`` (top-level tables, arrays of tables, values) as a TOML text."""
    lines = [f"{json.dumps(k)} = {_inline(v)}" for k, v in doc.items() if not isinstance(v, (dict, list))]
    for key, v in doc.items():
        if isinstance(v, dict):
            lines += [f"[{key}]"] + [f"{json.dumps(k)} = {_inline(x)}" for k, x in v.items()]
        elif isinstance(v, list) and v and all(isinstance(t, dict) for t in v):
            for t in v:
                lines += [f"[[{key}]]"] + [f"{json.dumps(k)} = {_inline(x)}" for k, x in t.items()]
        elif isinstance(v, list):
            lines.insert(0, f"{json.dumps(key)} = {_inline(v)}")
    return "\n".join(lines) + "\n"


def seed_scenes() -> list[bytes]:
    return [text.encode() for text in (
        '[scene]\nwidth = 16\nheight = 9\n[camera]\nphi_degrees = 30\ntheta = 0.2\nradius = 4\n'
        '[light]\ndirection = [-1, 1, 0.5]\nambient = 0.1\n[[mesh]]\nname = "m"\npath = "tiny.comp3811bin"\n'
        '[[draw]]\nmesh = "m"\ntransform = [{ rotate_y = 30 }, { scale = 0.5 }]\n',
        '[[mesh]]\nname = "p"\npath = "tiny.ply"\ncenter = true\nscale_to = 2\nnormals = "area"\n'
        '[[mesh]]\nname = "c"\ncylinder = { capped = false, subdivs = 5, pre_transform = [{ scale = [2, 1, 1] }] }\n'
        '[[draw]]\nmesh = "p"\nshading = "normals"\n[[draw]]\nmesh = "c"\ngrid = { count = [2, 1, 2], spacing = [1, 1, 1] }\n'
        '[projection]\nfov_y_degrees = 45\nnear = 0.5\nfar = 20\n',
    )]  # fmt: skip


def scene_folder(folder: Path) -> None:
    """The files the scene inputs name: a tiny mesh of each format, and a FIFO."""
    (folder / "tiny.comp3811bin").write_bytes(seed_comp3811bin()[2])
    (folder / "tiny.ply").write_bytes(seed_ply(text=False)[1])
    if not (folder / "fifo.ply").exists():
        os.mkfifo(folder / "fifo.ply")


# ---- the checks --------------------------------------------------------------------------


@contextlib.contextmanager
def _bounded():
    """Fail an input that runs longer than SECONDS_PER_INPUT; keep library warnings quiet."""

    def expired(signum, frame):
        raise AssertionError(f"an input ran longer than {SECONDS_PER_INPUT} s")

    previous = signal.signal(signal.SIGALRM, expired)
    signal.setitimer(signal.ITIMER_REAL, SECONDS_PER_INPUT)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def _outcome(load, check_result):
    with _bounded():
        try:
            result = load()
        except SoftrasterError as exc:
            assert str(exc), f"{type(exc).__name__} without a message"
            return type(exc).__name__
    check_result(result)
    return "valid"


def check_comp3811bin(data: bytes, folder: Path, indexed: bool = False) -> str:
    path = folder / "input.comp3811bin"
    path.write_bytes(data)

    def valid(mesh):
        for a in (mesh.positions, mesh.colors, mesh.normals):
            assert a.dtype == np.float32 and a.ndim == 2 and a.shape[1] == 3 and np.isfinite(a).all()
        if mesh.is_indexed:
            assert mesh.indices.size % 3 == 0 and (mesh.indices.size == 0 or int(mesh.indices.max()) < mesh.vertex_count)
        else:
            assert mesh.vertex_count % 3 == 0

    return _outcome(lambda: load_comp3811bin(path, indexed=indexed), valid)


def check_ply(data: bytes, folder: Path) -> str:
    path = folder / "input.ply"
    path.write_bytes(data)

    def valid(mesh):
        v = len(mesh.positions)
        assert mesh.positions.shape == (v, 3) and np.isfinite(mesh.positions).all()
        t = mesh.triangles
        assert t.ndim == 2 and t.shape[1] == 3 and t.dtype == np.int64 and ((t >= 0) & (t < v)).all()

    return _outcome(lambda: read_ply(path), valid)


def check_scene_text(text: bytes | str, folder: Path) -> str:
    path = folder / "input.toml"
    path.write_bytes(text.encode("utf-8", "surrogatepass") if isinstance(text, str) else text)
    return _outcome(lambda: load_scene_file(path), lambda scene: isinstance(scene, Scene) or pytest_fail(scene))


def check_image(item: tuple[str, bytes], folder: Path) -> str:
    suffix, data = item
    path = folder / f"input{suffix}"
    path.write_bytes(data)

    def valid(img):
        assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3 and 0 not in img.shape

    return _outcome(lambda: load_image(path), valid)


def pytest_fail(value):
    raise AssertionError(f"not a valid result: {value!r}")


def mutated_images():
    seeds = seed_images()
    ops = st.lists(st.tuples(st.sampled_from(_OPS), st.integers(0, 1 << 16), st.binary(max_size=12)), max_size=5)
    return st.builds(lambda seed, o: (seed[0], _mutate(seed[1], o)), st.sampled_from(seeds), ops)


def random_ops(rng, most: int = 4):
    """Mutations as :func:`mutated` draws them, from a ``random.Random`` (cheap: the long mode
    varies each drawn input many times)."""
    return [(rng.choice(_OPS), rng.randrange(1 << 16), rng.randbytes(rng.randrange(13))) for _ in range(rng.randrange(1, most + 1))]


def _vary_bytes(x: bytes, rng) -> bytes:
    return _mutate(x, random_ops(rng))


#: name -> (strategy, check, vary): ``vary(input, rng)`` makes a further input from a drawn one
TARGETS = {
    "comp3811bin": (st.tuples(mutated(seed_comp3811bin()), st.booleans()), lambda x, f: check_comp3811bin(x[0], f, x[1]),
                    lambda x, rng: (_vary_bytes(x[0], rng), rng.random() < 0.5)),
    "PLY binary": (mutated(seed_ply(text=False)), check_ply, _vary_bytes),
    "PLY ASCII": (mutated(seed_ply(text=True)), check_ply, _vary_bytes),
    "scene file (mutated TOML)": (mutated(seed_scenes()), check_scene_text, _vary_bytes),
    "scene parser (generated)": (scene_documents.map(to_toml), check_scene_text,
                                 lambda x, rng: _vary_bytes(x.encode("utf-8", "surrogatepass") if isinstance(x, str) else x, rng)),
    "image (PNG, .npy)": (mutated_images(), check_image, lambda x, rng: (x[0], _vary_bytes(x[1], rng))),
}
