"""The GL backend: the same ``Scene`` on a real OpenGL 4.3 context, running the seed's GLSL.

This is the independent check of the reference (``DESIGN.md``, "The seam"): nothing here
shares code with ``softraster.pipeline`` except the scene's uniforms and the final sRGB
encoder of the ``float_target`` mode. It does what the exercise's C++ program does:

* the seed's shaders verbatim (``assets/shaders/default.vert`` with ``default.frag``, or
  ``normals.frag`` for ``shading="normals"``);
* uniforms at the seed's locations: 0 ``uProjCameraWorld`` (mat4), 1 ``uNormalMatrix``
  (mat3), 2 ``uLightDir``, 3 ``uLightDiffuse``, 4 ``uSceneAmbient``. moderngl addresses
  uniforms by name, so they are set by name, and every render first checks that each name
  sits at the seed's location (a shader edit that moved one fails loudly);
* attributes 0 ``iPosition``, 1 ``iColor``, 2 ``iNormal``, each its own tightly packed
  ``vec3`` float buffer, indices as ``uint32`` (``glDrawElements(GL_UNSIGNED_INT)``);
* ``GL_FRAMEBUFFER_SRGB``, ``GL_DEPTH_TEST`` with ``GL_LESS``, ``GL_CULL_FACE`` (back,
  CCW front) as the scene says, a ``GL_SRGB8_ALPHA8`` colour and a 24-bit depth attachment;
* one draw call per ``Draw``, then ``glFinish`` and ``glReadPixels``.

Matrices are row-major in softraster; ``glUniformMatrix*fv`` (which moderngl calls with
``transpose=GL_FALSE``) reads column-major bytes, so ``M.T``'s bytes are uploaded, which is
what the seed's ``transpose=GL_TRUE`` amounts to.

GL's rows run bottom-up. :func:`_read` flips them: this is the one place in softraster where
that flip exists (``DESIGN.md``, "Conventions").

Two colour modes:

* default: the ``SRGB8_ALPHA8`` target, exactly the seed's framebuffer. ``Frame.color`` is
  what the GL stored; ``Frame.linear`` is *decoded* from those 8 bits and so only
  approximate (within half an sRGB step).
* ``float_target=True``: an ``RGBA32F`` target holds the shader's output unrounded;
  ``Frame.linear`` is that (clamped to [0, 1]) and ``Frame.color`` is encoded with the
  reference's exactly rounded encoder. This removes llvmpipe's inexact sRGB encoder (off by
  one on ~7 % of values, ``docs/GL-ORACLE.md``) from a comparison of shading.

GL does not say which primitive won a pixel. ``primitive_ids=True`` renders the scene a
second time with the same vertex shader and state and a small fragment shader that writes
``gl_PrimitiveID`` plus the draw's first submission index into an ``R32I`` target; without
it ``Frame.primitive`` is ``None`` (so ``Frame.covered`` raises, saying so) and
``Frame.extras["primitive_ids"]`` is ``False``.
"""

from __future__ import annotations

import mmap
import os
import struct
import time
from dataclasses import dataclass

import numpy as np

from ..assets import asset
from ..frame import Frame
from ..gl_context import create_context, framebuffer_attachments
from ..mesh import SimpleMeshData
from ..pipeline import output
from ..pipeline.render import draw_offsets
from ..scene import Scene

F32 = np.float32

# GL enums moderngl has no name for (or that it only defines once imported)
GL_TRIANGLES = 0x0004
GL_FRAMEBUFFER_SRGB = 0x8DB9
GL_SRGB8_ALPHA8 = 0x8C43

#: The seed's uniform and attribute locations (``docs/SCENES.md``, "Program setup").
SEED_LOCATIONS = {
    "uProjCameraWorld": 0, "uNormalMatrix": 1, "uLightDir": 2, "uLightDiffuse": 3, "uSceneAmbient": 4,
    "iPosition": 0, "iColor": 1, "iNormal": 2,
}
FRAGMENT_SHADERS = {"lit": "shaders/default.frag", "normals": "shaders/normals.frag"}

#: softraster's own fragment shader for the primitive-id pass (not a seed shader). It sits
#: behind the seed's vertex shader, so positions, clipping, coverage and depth are those of
#: the colour pass; ``flat`` integers need no interpolation, so the ids are exact.
PRIMITIVE_ID_FRAG = """#version 430
layout( location = 5 ) uniform int uFirstPrimitive;  // submission index of the draw's triangle 0
layout( location = 0 ) out int oPrimitive;
void main()
{
	oPrimitive = uFirstPrimitive + gl_PrimitiveID;
}
"""
ID_UNIFORM_LOCATION = 5  # uFirstPrimitive: the first location the seed leaves free
_ID_LIMIT = 2**31  # ids travel as GLSL int


class GLCheckError(RuntimeError):
    """The OpenGL context does not do what the seed's program relies on (so it cannot serve
    as an oracle): an sRGB clear that is not encoded, a uniform at the wrong location, a GL
    error. The message says what was seen."""


@dataclass(eq=False)
class GLMesh:
    """One mesh in GL buffer objects: three tightly packed ``vec3`` float buffers and, for an
    indexed mesh, a ``uint32`` index buffer.

    Attributes
    ----------
    positions, colors, normals : moderngl.Buffer
        ``12 * vertex_count`` bytes each (at least 4: GL buffers cannot be empty).
    indices : moderngl.Buffer or None
        ``4 * index_count`` bytes; ``None`` for a triangle soup.
    vertex_count, index_count : int
    """

    positions: object
    colors: object
    normals: object
    indices: object | None
    vertex_count: int
    index_count: int = 0

    @property
    def is_indexed(self) -> bool:
        return self.indices is not None

    @property
    def element_count(self) -> int:
        """How many vertices the draw call submits (``glDrawArrays``/``glDrawElements`` count)."""
        return self.index_count if self.is_indexed else self.vertex_count

    def release(self) -> None:
        for buf in (self.positions, self.colors, self.normals, self.indices):
            if buf is not None:
                buf.release()


def _buffer(ctx, data) -> object:
    """A GL buffer holding ``data`` (a bytes-like object); 4 bytes of zeros if it is empty."""
    with memoryview(data).cast("B") as view:  # released at once: it may point into an mmap
        return ctx.buffer(view) if view.nbytes else ctx.buffer(reserve=4)


def _comp3811bin_body_error(view, offsets, v: int, i: int):
    """The first content error of a mapped ``.comp3811bin`` (``(section, message)``), or None.

    Its NumPy views of the mapping die when it returns, never held by a traceback (an mmap
    cannot close while a view into it exists).
    """
    idx = np.frombuffer(view, "<u4", count=i, offset=int(offsets[0]))
    if i and int(idx.max()) >= v:
        bad = int(np.argmax(idx >= v))
        return f"indices: indices[{bad}] = {int(idx[bad])} >= vertex count V = {v}"
    for k, name in enumerate(("positions", "colors", "normals"), start=1):
        finite = np.isfinite(np.frombuffer(view, "<f4", count=3 * v, offset=int(offsets[k])))
        if not finite.all():
            return f"{name}: vertex {int(np.argmax(~finite)) // 3} is not finite"
    return None


def upload_mesh(ctx, mesh: SimpleMeshData) -> GLMesh:
    """Copy ``mesh`` into new GL buffers of ``ctx`` (call inside ``with ctx:``)."""
    idx = None if mesh.indices is None else _buffer(ctx, mesh.indices)
    return GLMesh(
        _buffer(ctx, mesh.positions), _buffer(ctx, mesh.colors), _buffer(ctx, mesh.normals), idx,
        mesh.vertex_count, 0 if mesh.indices is None else mesh.indices.size,
    )


def upload_comp3811bin_direct(ctx, path) -> GLMesh:
    """Load a ``.comp3811bin`` file straight into GL buffers, indexed, without a soup between.

    The file is memory-mapped and each section is handed to ``glBufferData`` as a view of the
    mapping, so no Python copy of the mesh is ever made (moderngl has no ``glMapBuffer``; the
    driver's copy from the mapped pages is the only one). The header, the file size and the
    index range are checked as :func:`softraster.formats.comp3811bin.load_comp3811bin` checks
    them; attributes are checked to be finite.

    Parameters
    ----------
    ctx : moderngl.Context
        Current context (call inside ``with ctx:``).
    path : str or os.PathLike

    Returns
    -------
    GLMesh
        Indexed; the caller releases it. Pass it to :func:`render` as
        ``gl_meshes={mesh: glmesh}`` for a ``Draw`` whose ``mesh`` is the same file's data.

    Raises
    ------
    MeshFormatError
        Bad magic, truncated file, ``I % 3``, an index ``>= V`` or a non-finite attribute.

    Notes
    -----
    The file's little-endian bytes go to GL unchanged: right on every little-endian host
    (all the GL platforms this project targets).
    """
    from ..errors import MeshFormatError
    from ..formats.comp3811bin import HEADER_SIZE, MAGIC, size_of

    path = os.fspath(path)
    size = os.stat(path).st_size
    if size < HEADER_SIZE:
        raise MeshFormatError(f"{path}: counts: file is {size} bytes, the header needs {HEADER_SIZE}")
    with open(path, "rb") as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as mm:
        if mm[: len(MAGIC)] != MAGIC:
            raise MeshFormatError(f"{path}: magic: expected bytes {MAGIC.hex(' ')}, got {mm[:len(MAGIC)].hex(' ')}")
        v, i = struct.unpack_from("<II", mm, len(MAGIC))
        if i % 3:
            raise MeshFormatError(f"{path}: counts: index count I = {i} is not a multiple of 3")
        if size < size_of(v, i):
            raise MeshFormatError(f"{path}: truncated: the counts (V = {v}, I = {i}) need {size_of(v, i)} bytes, "
                                  f"the file has {size}")
        offsets = np.cumsum([HEADER_SIZE, 4 * i, 12 * v, 12 * v, 12 * v])
        view = memoryview(mm)
        try:
            error = _comp3811bin_body_error(view, offsets, v, i)
            if error is None:
                bufs = [_buffer(ctx, view[offsets[k]:offsets[k + 1]]) for k in range(4)]
        finally:
            view.release()  # before the mapping closes (mmap refuses to close while exported)
    if error is not None:
        raise MeshFormatError(f"{path}: {error}")
    return GLMesh(bufs[1], bufs[2], bufs[3], bufs[0], v, i)


def _program(ctx, fragment_source: str):
    """The seed's vertex shader with ``fragment_source``; checks the seed's locations."""
    program = ctx.program(vertex_shader=asset("shaders/default.vert").read_text(), fragment_shader=fragment_source)
    for name in program:
        member = program[name]
        want = ID_UNIFORM_LOCATION if name == "uFirstPrimitive" else SEED_LOCATIONS.get(name)
        if want is not None and getattr(member, "location", want) != want:
            program.release()
            raise GLCheckError(f"{name} is at location {member.location}, the seed puts it at {want}")
    return program


def fragment_source(shading: str, renormalize: bool = True, output_gamma: float | None = None) -> str:
    """The seed's fragment shader for ``shading``; ``renormalize=False`` drops its
    ``normalize(v2fNormal)``, ``output_gamma`` appends ``oColor = pow(oColor, vec3(1 / gamma))``
    (the mistakes a ``Draw`` may ask for, see :class:`~softraster.scene.Draw`)."""
    source = asset(FRAGMENT_SHADERS[shading]).read_text()
    edits = [] if renormalize else [("normalize(v2fNormal)", "v2fNormal")]
    if output_gamma is not None:
        edits.append(("\n}", f"\n\toColor = pow(max(oColor, vec3(0.0)), vec3(1.0 / {float(output_gamma)!r}));\n}}"))
    for old, new in edits:
        if source.count(old) != 1:
            raise GLCheckError(f"{FRAGMENT_SHADERS[shading]}: expected one {old!r} to change, found {source.count(old)}")
        source = source.replace(old, new)
    return source


def _vertex_array(ctx, program, mesh: GLMesh):
    """A VAO binding ``mesh``'s buffers to attributes 0, 1, 2 of ``program``.

    The linker drops attributes a program does not use (``iColor`` behind ``normals.frag``,
    ``iColor``/``iNormal`` behind the id shader), and moderngl refuses to bind an inactive
    name, so only the active ones are bound.
    """
    content = [(buf, "3f", name) for buf, name in
               ((mesh.positions, "iPosition"), (mesh.colors, "iColor"), (mesh.normals, "iNormal")) if name in program]
    return ctx.vertex_array(program, content, index_buffer=mesh.indices, index_element_size=4)


def _set(program, name: str, value: np.ndarray) -> None:
    """Write a uniform's bytes if ``program`` has it (the linker drops unused ones)."""
    if name in program:
        program[name].write(np.ascontiguousarray(value, dtype=F32).tobytes())


def _read(fbo, components: int, dtype: str, attachment: int = 0) -> np.ndarray:
    """``glReadPixels`` of a whole attachment as ``(H, W, components)``, row 0 at the top.

    GL returns rows bottom-up; this is softraster's only flip of them.
    """
    w, h = fbo.size
    np_dtype = {"f1": np.uint8, "f4": np.float32, "i4": np.int32}[dtype]
    raw = fbo.read(components=components, dtype=dtype, attachment=attachment, alignment=1)
    return np.frombuffer(raw, np_dtype).reshape(h, w, components)[::-1].copy()


def _check_clear(fbo, scene: Scene, float_target: bool) -> None:
    """Raise :class:`GLCheckError` unless the cleared pixel (0, 0) holds the clear colour.

    Catches Mesa's sRGB clear bug (``docs/GL-ORACLE.md``): an sRGB target cleared with
    ``GL_FRAMEBUFFER_SRGB`` off and later on may store 0.2 as 51 instead of 124.
    """
    clear = output.clamp01(scene.clear_color)
    if float_target:
        got = np.frombuffer(fbo.read(viewport=(0, 0, 1, 1), components=3, dtype="f4"), np.float32)
        if not np.array_equal(output.clamp01(got), clear):
            raise GLCheckError(f"cleared RGBA32F pixel holds {got.tolist()}, expected {clear.tolist()}")
        return
    got = np.frombuffer(fbo.read(viewport=(0, 0, 1, 1), components=3), np.uint8).astype(int)
    want = output.encode(clear, scene.srgb).astype(int)
    # llvmpipe's sRGB encoder may be one off (docs/GL-ORACLE.md); an unencoded clear is far off
    if np.max(np.abs(got - want)) > 1:
        linear = output.encode(clear, False).astype(int)
        hint = (" (stored unencoded: the sRGB clear bug; GL_FRAMEBUFFER_SRGB must be enabled once, "
                "before the first clear)") if scene.srgb and np.array_equal(got, linear) else ""
        raise GLCheckError(
            f"clear colour {clear.tolist()} reads back as {got.tolist()}, expected {want.tolist()}{hint}")


def _set_state(ctx, scene: Scene, srgb_encode: bool) -> None:
    """The seed's global state, set in full (a caller's context may carry any state)."""
    import moderngl

    flags = moderngl.NOTHING  # blending, point size, rasterizer discard: off
    if scene.depth_test:
        flags |= moderngl.DEPTH_TEST
    if scene.cull_back_faces:
        flags |= moderngl.CULL_FACE
    ctx.enable_only(flags)
    ctx.depth_func = "<"  # GL_LESS
    ctx.front_face = "ccw"
    ctx.cull_face = "back"
    ctx.wireframe = False
    if srgb_encode:
        ctx.enable_direct(GL_FRAMEBUFFER_SRGB)
    else:
        ctx.disable_direct(GL_FRAMEBUFFER_SRGB)


def _draw_all(scene: Scene, programs: dict, vaos: dict, offsets, progress=None, id_pass=False) -> None:
    """One draw call per ``Draw``, in order, with the seed's uniforms."""
    light = scene.light
    for k, draw in enumerate(scene.draws):
        program = programs["id" if id_pass else draw.shader_key]
        proj_camera_world, normal_matrix = scene.uniforms(draw)
        _set(program, "uProjCameraWorld", proj_camera_world.T)  # column-major bytes, see module doc
        _set(program, "uNormalMatrix", normal_matrix.T)
        _set(program, "uLightDir", light.direction)
        _set(program, "uLightDiffuse", light.diffuse)
        _set(program, "uSceneAmbient", light.ambient)
        if id_pass:
            program["uFirstPrimitive"].value = int(offsets[k])
        vao, count = vaos[(id(program), draw.mesh)]
        if count:
            vao.render(mode=GL_TRIANGLES, vertices=count)  # glDrawArrays, or glDrawElements with indices
        if progress is not None:
            progress(k + 1, len(scene.draws))


def render(scene: Scene, progress=None, ctx=None, float_target: bool = False, primitive_ids: bool = False,
           gl_meshes: dict | None = None, **_options) -> Frame:
    """Render ``scene`` on a real OpenGL context with the seed's shaders.

    Parameters
    ----------
    scene : Scene
    progress : callable, optional
        ``progress(done, total)`` after each draw call is issued.
    ctx : moderngl.Context, optional
        A context to render on (it is made current for the call and left to its owner).
        ``None``: a new standalone EGL context is created and released.
    float_target : bool
        Render into ``RGBA32F`` and encode in NumPy (exact sRGB); see the module docstring.
    primitive_ids : bool
        Run the primitive-id pass to fill ``Frame.primitive``.
    gl_meshes : dict, optional
        ``{SimpleMeshData: GLMesh}`` already uploaded into ``ctx`` (e.g. by
        :func:`upload_comp3811bin_direct`); used instead of uploading those meshes, not released.

    Returns
    -------
    Frame
        ``color (H, W, 3) uint8``, ``linear (H, W, 3) float32``, ``depth (H, W) float32``
        (read as ``GL_FLOAT`` from the 24-bit buffer), ``primitive (H, W) int64`` with
        ``primitive_ids=True`` (else ``None``), row 0 at the top. ``renderer`` is ``GL_RENDERER``. ``extras``: ``primitive_ids``,
        ``float_target``, ``attachments`` (what the driver allocated), ``meshes_uploaded``,
        ``draw_seconds`` (wall time from the first clear through ``glFinish``),
        ``readback_seconds``, and with ids ``id_pass_depth_identical`` (the id pass left the
        same depth buffer: both passes covered and won the same pixels).

    Raises
    ------
    GLUnavailableError
        No OpenGL 4.3 context can be created (the message says what to install).
    GLCheckError
        The context misbehaves (see :class:`GLCheckError`).
    """
    if not isinstance(scene, Scene):
        raise TypeError(f"render: expected a Scene, got {type(scene).__name__}")
    offsets = draw_offsets(scene)
    if primitive_ids and offsets[-1] >= _ID_LIMIT:
        raise ValueError(f"scene has {offsets[-1]:,} triangles; primitive ids need fewer than {_ID_LIMIT:,}")
    own = ctx is None
    if own:
        ctx = create_context()
    try:
        # make ctx current: another context may have been made current (and released) since
        with ctx:
            return _render(ctx, scene, offsets, progress, float_target, primitive_ids, dict(gl_meshes or {}))
    finally:
        if own:
            ctx.release()


def draw_programs(ctx, scene: Scene, created: list, primitive_ids: bool = False) -> dict:
    """The programs of ``scene``'s draws: shader key -> program, each key once (and ``"id"``:
    the primitive-id pass's, with ``primitive_ids``); each is appended to ``created``."""
    programs = {}
    for key in dict.fromkeys(d.shader_key for d in scene.draws):
        programs[key] = _program(ctx, fragment_source(*key))
        created.append(programs[key])
    if primitive_ids:
        programs["id"] = _program(ctx, PRIMITIVE_ID_FRAG)
        created.append(programs["id"])
    return programs


def draw_vertex_arrays(ctx, scene: Scene, programs: dict, meshes: dict, created: list) -> dict:
    """``(id(program), mesh) -> (VAO, element count)``: one VAO per program and distinct mesh
    object that ``scene``'s draws use (with the id pass's program where ``programs`` has it).

    ``meshes`` maps each draw's ``SimpleMeshData`` to its uploaded :class:`GLMesh`; each VAO
    is appended to ``created``."""
    vaos = {}
    for draw in scene.draws:
        for key in ((draw.shader_key, "id") if "id" in programs else (draw.shader_key,)):
            program = programs[key]
            if (id(program), draw.mesh) not in vaos:
                vao = _vertex_array(ctx, program, meshes[draw.mesh])
                created.append(vao)
                vaos[(id(program), draw.mesh)] = (vao, meshes[draw.mesh].element_count)
    return vaos


def render_target(ctx, size: tuple[int, int], float_target: bool, created: list):
    """The framebuffer the colour pass draws into: an sRGB8 (``float_target``: RGBA32F) colour
    texture and a 24-bit depth renderbuffer of ``size`` (W, H); the three are appended to ``created``."""
    # moderngl ignores internal_format for renderbuffers, so the colour target is a texture
    if float_target:
        color = ctx.texture(size, 4, dtype="f4")  # GL_RGBA32F
    else:
        color = ctx.texture(size, 4, dtype="f1", internal_format=GL_SRGB8_ALPHA8)
    depth = ctx.depth_renderbuffer(size)  # moderngl allocates GL_DEPTH_COMPONENT24
    fbo = ctx.framebuffer([color], depth)
    created += [color, depth, fbo]
    return fbo


def _render(ctx, scene, offsets, progress, float_target, primitive_ids, preloaded) -> Frame:
    size = (scene.width, scene.height)
    created = []  # every GL object made here, released in reverse order at the end
    previous_fbo = ctx.fbo
    try:
        programs = draw_programs(ctx, scene, created, primitive_ids)

        # each distinct mesh object once (the roll: 400 draws, one mesh)
        meshes = {}
        t0 = time.perf_counter()
        for draw in scene.draws:
            if draw.mesh not in meshes:
                gm = preloaded.get(draw.mesh)
                if gm is None:
                    gm = upload_mesh(ctx, draw.mesh)
                    created.append(gm)
                elif (gm.vertex_count, gm.index_count, gm.is_indexed) != (
                        draw.mesh.vertex_count, 0 if draw.mesh.indices is None else draw.mesh.indices.size,
                        draw.mesh.is_indexed):
                    raise ValueError("gl_meshes: a GLMesh's counts differ from its SimpleMeshData's")
                meshes[draw.mesh] = gm
        vaos = draw_vertex_arrays(ctx, scene, programs, meshes, created)
        upload_seconds = time.perf_counter() - t0

        fbo = render_target(ctx, size, float_target, created)
        depth = fbo.depth_attachment
        attachments = framebuffer_attachments(fbo)

        # -- the colour pass: what the seed's program does each frame ------------------------
        t0 = time.perf_counter()
        fbo.use()
        _set_state(ctx, scene, srgb_encode=scene.srgb and not float_target)  # once, before the clear
        fbo.clear(*(float(c) for c in scene.clear_color), 1.0, depth=1.0)
        _check_clear(fbo, scene, float_target)
        _draw_all(scene, programs, vaos, offsets, progress)
        ctx.finish()
        draw_seconds = time.perf_counter() - t0

        t0 = time.perf_counter()
        if float_target:
            linear = output.clamp01(_read(fbo, 3, "f4"))
            color8 = output.encode(linear, scene.srgb)
        else:
            color8 = _read(fbo, 3, "f1")
            scaled = color8 / 255.0
            # approximate: the 8-bit code's centre, not the shader's value
            linear = (output.srgb_to_linear(scaled) if scene.srgb else scaled).astype(F32)
        depth_win = _read(fbo, 1, "f4", attachment=-1)[:, :, 0]
        readback_seconds = time.perf_counter() - t0

        extras = {"primitive_ids": primitive_ids, "float_target": float_target, "attachments": attachments,
                  "meshes_uploaded": sum(1 for gm in meshes.values() if gm not in preloaded.values()),
                  "upload_seconds": upload_seconds, "draw_seconds": draw_seconds,
                  "readback_seconds": readback_seconds}

        # -- the primitive-id pass: same vertex shader, same state, fresh depth --------------
        if primitive_ids:
            ids = ctx.texture(size, 1, dtype="i4")  # GL_R32I
            id_fbo = ctx.framebuffer([ids], depth)
            created += [ids, id_fbo]
            id_fbo.use()
            id_fbo.clear(depth=1.0)  # glClear of an integer colour buffer is undefined ...
            ids.write(np.full(size[0] * size[1], -1, np.int32).tobytes())  # ... so write -1 instead
            _draw_all(scene, programs, vaos, offsets, id_pass=True)
            ctx.finish()
            primitive = _read(id_fbo, 1, "i4")[:, :, 0].astype(np.int64)
            extras["id_pass_depth_identical"] = bool(np.array_equal(_read(id_fbo, 1, "f4", -1)[:, :, 0], depth_win))
        else:
            primitive = None  # not known: Frame.covered says so rather than claim "nothing covered"

        error = ctx.error
        if error != "GL_NO_ERROR":
            raise GLCheckError(f"OpenGL reported {error} while rendering")
        return Frame(color=color8, linear=linear, depth=depth_win, primitive=primitive, draw_offsets=offsets,
                     renderer=ctx.info["GL_RENDERER"], extras=extras)
    finally:
        # moderngl re-binds its notion of the current framebuffer whenever it makes a new one;
        # left pointing at our deleted framebuffer, the caller's next ctx.framebuffer() would
        # raise GL_INVALID_OPERATION. Bind what was bound before (framebuffer 0 if nothing).
        (previous_fbo if previous_fbo is not None else ctx.detect_framebuffer(0)).use()
        for obj in reversed(created):
            obj.release()
