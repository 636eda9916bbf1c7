"""Why does an image fail the cross-check? The mistakes people make, tested one by one.

Each known mistake is one small function in a registry (:data:`MISTAKES`):

* **image mistakes** transform the reference's admissible bounds into those of an image
  with that mistake (rows flipped, BGR, sRGB missing, ...): the re-check needs no render;
* **program mistakes** edit the scene into the program with that mistake (normal matrix
  without the inverse, culling off, ...): the re-check renders the edited scene;
* **file mistakes** look at the file alone (a JPEG); a **warning** too (a non-opaque alpha).

:func:`diagnose` re-checks the image under each mistake in turn. A mistake is reported when,
assumed, it leaves at most :data:`REPORT_LEFTOVER` (1 %) of the unexplained pixels
unexplained; its *share* is ``1 - leftover / unexplained`` (pixels that the mistake breaks
count against it). The cheapest come first, each stage only when the ones before explain
nothing: image mistakes, then pairs of them (flipped *and* BGR), then program mistakes, a
render each. Those are screened against the mistaken render's colour alone
(:func:`_screen`); only the best :data:`FULL_CHECKS` get full bounds.

Adding a mistake is adding one decorated function (and its test in ``tests/test_diagnose.py``).
A different image size is caught before anything is rendered (:func:`size_mismatch`).
"""

from __future__ import annotations

import dataclasses
import html
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from . import vmlib
from .compare import load_image_and_format
from .mesh import SimpleMeshData
from .pipeline import output
from .scene import DirectionalLight, Scene

#: a mistake is reported when, assumed, it leaves at most this share of the unexplained
#: pixels unexplained (the rest: noise such as another encoder's rounding beyond +-1)
REPORT_LEFTOVER = 0.01
#: program mistakes whose screening leaves more than this share unexplained get no full check
#: (the screening of the mistake actually made leaves about 0.1 % on the tests' plants: the
#: full check only recovers edge pixels of the regions the mistake changes)
SCREEN_LEFTOVER = 0.1
#: how many screened program mistakes get full bounds (each costs a tolerance computation)
FULL_CHECKS = 3
#: scenes with this many triangles render their mistakes with the Numba backend by default
#: (the roll: 69 M triangles, 5-11 s a render in NumPy, under 1 s in Numba)
NUMBA_TRIANGLES = 1_000_000
#: Pillow formats whose compression changes pixel values
LOSSY_FORMATS = ("JPEG", "MPO", "JPEG2000")


@dataclass(frozen=True)
class Mistake:
    """One known mistake.

    name : str -- short id (``"rows-flipped"``)
    kind : str -- ``"image"``, ``"program"``, ``"file"`` (a property of the file that makes
        pixels unexplained) or ``"warning"`` (one worth saying that makes none by itself)
    cause, fix : str -- what is wrong and what to change, for the report
    apply : callable -- image: ``(lower, upper, evidence) -> (lower', upper') | None``;
        program: ``(scene) -> Scene | None``; file, warning: ``(evidence) -> str | None`` (a detail).
        ``None``: the mistake cannot apply here (or changes nothing).
    """

    name: str
    kind: str
    cause: str
    fix: str
    apply: Callable


#: name -> Mistake, in the order they are tested (ties are reported in this order)
MISTAKES: dict[str, Mistake] = {}


def _mistake(kind: str, name: str, cause: str, fix: str):
    def register(fn):
        MISTAKES[name] = Mistake(name, kind, cause, fix, fn)
        return fn
    return register


@dataclass
class ImageFacts:
    """What the file said beyond its RGB: ``format`` (Pillow's name, e.g. ``"PNG"``, or
    ``"NPY"``) and ``alpha`` ((H, W) uint8, or None where the file has no alpha)."""

    format: str | None = None
    alpha: np.ndarray | None = None


def load_image_with_facts(path) -> tuple[np.ndarray, ImageFacts]:
    """An image file's ``(H, W, 3) uint8`` RGB, as :func:`softraster.compare.load_image` reads
    it, and what that drops (its format and alpha channel), from one read of the file.

    Read with ``load_image``'s checks (a regular file, 8 bits per channel, the pixel limit) and
    raising its errors."""
    pixels, fmt = load_image_and_format(path, alpha=True)  # (H, W, 4) where the file has alpha
    if pixels.shape[2] != 4:
        return pixels, ImageFacts(fmt, None)
    return np.ascontiguousarray(pixels[:, :, :3]), ImageFacts(fmt, pixels[:, :, 3].copy())


@dataclass
class _Evidence:
    scene: Scene
    facts: ImageFacts


def size_mismatch(scene: Scene, image_shape, how: str = "--width {w} --height {h}") -> str | None:
    """The message for an image of ``image_shape`` ((H, W, ...)) that is not ``scene``'s size, else None.

    ``how`` says how to check it at its own size, with ``{w}`` and ``{h}`` (default: the CLI's flags).
    """
    h, w = int(image_shape[0]), int(image_shape[1])
    if (w, h) == (scene.width, scene.height):
        return None
    return (f"the image is {w}x{h} but the scene renders at {scene.width}x{scene.height} (width x height): "
            f"another window size; check it at its own size with {how.format(w=w, h=h)}")


# ---- file mistakes ------------------------------------------------------------------------


@_mistake("file", "lossy-file", "the image is stored in a lossy format",
          "compression artefacts show as unexplained pixels; save it as PNG")
def _lossy(evidence):
    fmt = evidence.facts.format
    return f"{fmt}" if fmt in LOSSY_FORMATS else None


@_mistake("warning", "alpha-not-opaque", "the image's alpha channel is not opaque",
          "viewers show those pixels see-through; write alpha 1 (glClearColor(r, g, b, 1.0), "
          "an opaque fragment output) or save RGB")
def _alpha_warning(evidence):
    alpha = evidence.facts.alpha
    if alpha is None or alpha.min() == 255:
        return None
    return f"{int((alpha < 255).sum()):,} pixels have alpha < 255"


# ---- image mistakes: (lower, upper) of the reference -> of an image with the mistake ------


@_mistake("image", "rows-flipped", "the image is upside down (glReadPixels returns the bottom row first)",
          "flip it")
def _flipped(lower, upper, evidence):
    return lower[::-1], upper[::-1]


@_mistake("image", "bgr", "the channels are in BGR order", "read or save the pixels as RGB (GL_RGB, not GL_BGR)")
def _bgr(lower, upper, evidence):
    return lower[:, :, ::-1], upper[:, :, ::-1]


def _code_map(lower, upper, curve):
    """Bounds through a monotone curve on [0, 1]: codes ``c -> curve(c / 255) * 255``, the
    lower end rounded down and the upper end up (the mistaken program rounds its own way)."""
    exact = curve(np.arange(256) / 255.0) * 255.0
    lo = np.clip(np.floor(exact), 0, 255).astype(np.uint8)
    hi = np.clip(np.ceil(exact), 0, 255).astype(np.uint8)
    return lo[lower], hi[upper]


@_mistake("image", "srgb-missing", "the sRGB encode is missing (the image holds linear values)",
          "enable GL_FRAMEBUFFER_SRGB with an sRGB framebuffer (or encode in the shader)")
def _srgb_missing(lower, upper, evidence):
    return _code_map(lower, upper, output.srgb_to_linear) if evidence.scene.srgb else None


@_mistake("image", "srgb-twice", "the sRGB encode is applied twice",
          "encode once: either GL_FRAMEBUFFER_SRGB or a pow(c, 1/2.2) in the shader, not both")
def _srgb_twice(lower, upper, evidence):
    return _code_map(lower, upper, output.linear_to_srgb) if evidence.scene.srgb else None


def _shifted(a: np.ndarray, dx: int, dy: int, fill: int) -> np.ndarray:
    """``a`` moved ``dx`` pixels right and ``dy`` down; the uncovered border holds ``fill``."""
    h, w = a.shape[:2]
    out = np.full_like(a, fill)
    out[max(dy, 0):h + min(dy, 0), max(dx, 0):w + min(dx, 0)] = a[max(-dy, 0):h + min(-dy, 0), max(-dx, 0):w + min(-dx, 0)]
    return out


def _register_shift(where: str, dx: int, dy: int) -> None:
    def shift(lower, upper, evidence):  # what comes in at the border is unknown: anything
        return _shifted(lower, dx, dy, 0), _shifted(upper, dx, dy, 255)

    _mistake("image", f"shifted-{where}", f"the image is shifted one pixel {where}",
             "check glViewport(0, 0, w, h) and glReadPixels(0, 0, w, h)")(shift)


for _where, _dx, _dy in (("right", 1, 0), ("left", -1, 0), ("down", 0, 1), ("up", 0, -1)):
    _register_shift(_where, _dx, _dy)


@_mistake("image", "alpha-premultiplied", "the colour was multiplied by a non-opaque alpha",
          "write alpha 1 (glClearColor(r, g, b, 1.0), an opaque fragment output)")
def _premultiplied(lower, upper, evidence):
    alpha = evidence.facts.alpha
    if alpha is None or alpha.min() == 255 or alpha.shape != lower.shape[:2]:
        return None
    a = alpha[:, :, None] / 255.0
    return np.floor(lower * a).astype(np.uint8), np.ceil(upper * a).astype(np.uint8)


# ---- program mistakes: the scene as the mistaken program draws it -------------------------


def _same_direction(a: np.ndarray, b: np.ndarray) -> bool:
    """Two normal matrices that give the same normals (the vertex shader normalises)."""
    return np.allclose(a / np.linalg.norm(a), b / np.linalg.norm(b), rtol=0, atol=1e-7)


def _every_draw(scene: Scene, **changes) -> Scene:
    """``scene`` with the same ``Draw`` fields changed in every draw."""
    return scene.replace(draws=[dataclasses.replace(d, **changes) for d in scene.draws])


def _with_normal_matrices(scene: Scene, wrong: Callable) -> Scene | None:
    """Every draw uploads ``wrong(draw)`` as uNormalMatrix; None if that changes no draw."""
    draws = [dataclasses.replace(d, normal_matrix_override=wrong(d)) for d in scene.draws]
    if all(_same_direction(w.normal_matrix(), d.normal_matrix()) for w, d in zip(draws, scene.draws)):
        return None
    return scene.replace(draws=draws)


@_mistake("program", "normal-matrix-no-inverse",
          "the normal matrix is the model matrix's upper 3x3 (no inverse transpose)",
          "use transpose(inverse(mat3(model2world)))")
def _normal_upper(scene):
    return _with_normal_matrices(scene, lambda d: vmlib.mat44_to_mat33(d.model2world))


@_mistake("program", "normal-matrix-transpose-only",
          "the normal matrix is the transpose of the model's upper 3x3, without the inverse",
          "use transpose(inverse(mat3(model2world)))")
def _normal_transpose(scene):
    return _with_normal_matrices(scene, lambda d: vmlib.mat44_to_mat33(d.model2world).T)


@_mistake("program", "normals-not-renormalized",
          "the fragment shader does not renormalise the interpolated normal",
          "normalize(v2fNormal) in the fragment shader")
def _not_renormalized(scene):
    return _every_draw(scene, renormalize=False) if scene.draws else None


@_mistake("program", "shader-gamma",
          "the fragment shader gamma-encodes its output (pow(c, 1/2.2)) and the sRGB framebuffer encodes it again",
          "drop the pow: GL_FRAMEBUFFER_SRGB does the encoding")
def _shader_gamma(scene):
    return _every_draw(scene, output_gamma=2.2) if scene.srgb and scene.draws else None


def _with_light(scene: Scene, direction, normalize: bool) -> Scene | None:
    if not any(d.shading == "lit" for d in scene.draws):
        return None
    old = scene.light
    light = DirectionalLight(direction, old.diffuse, old.ambient, normalize=normalize)
    return None if np.array_equal(light.direction, old.direction) else scene.replace(light=light)


@_mistake("program", "light-not-normalized", "the light direction is not normalised",
          "normalize the light direction before glUniform3fv")
def _light_unnormalized(scene):
    return _with_light(scene, scene.light.given_direction, normalize=False)


@_mistake("program", "light-negated", "the light direction is negated (it must point towards the light)",
          "upload the direction towards the light, not the direction the light travels")
def _light_negated(scene):
    return _with_light(scene, -scene.light.direction, normalize=False)


@_mistake("program", "light-in-camera-space",
          "the light direction is given in camera space while the normals are in world space",
          "upload the world-space light direction (or transform the normals to camera space too)")
def _light_camera_space(scene):
    rotation = vmlib.mat44_to_mat33(scene.world2camera)
    return _with_light(scene, rotation @ scene.light.direction, normalize=False)


@_mistake("program", "normals-in-camera-space",
          "the normals are in camera space (normal matrix of world2camera @ model2world) while the light is in world space",
          "use the normal matrix of model2world alone (or transform the light to camera space too)")
def _normals_camera_space(scene):
    if not any(d.shading == "lit" for d in scene.draws):
        return None
    return _with_normal_matrices(scene, lambda d: vmlib.normal_matrix(scene.world2camera @ d.model2world))


@_mistake("program", "matrices-not-transposed",
          "the matrices are uploaded without transpose=GL_TRUE (vmlib's are row-major)",
          "glUniformMatrix4fv(loc, 1, GL_TRUE, ...) and glUniformMatrix3fv(loc, 1, GL_TRUE, ...)")
def _not_transposed(scene):
    if not scene.draws:
        return None
    # GL reads each matrix transposed: model2world carries the whole (P V M)^T
    draws = [dataclasses.replace(d, model2world=scene.uniforms(d)[0].T, normal_matrix_override=d.normal_matrix().T)
             for d in scene.draws]
    return scene.replace(draws=draws, camera=vmlib.identity(), projection=vmlib.identity())


@_mistake("program", "culling-off", "back-face culling is off", "glEnable(GL_CULL_FACE)")
def _culling_off(scene):
    return scene.replace(cull_back_faces=False) if scene.cull_back_faces and scene.draws else None


def _reversed_winding(mesh: SimpleMeshData) -> SimpleMeshData:
    if mesh.indices is not None:
        return SimpleMeshData(mesh.positions, mesh.colors, mesh.normals, mesh.indices.reshape(-1, 3)[:, ::-1].ravel())
    order = np.arange(mesh.vertex_count).reshape(-1, 3)[:, ::-1].ravel()
    return SimpleMeshData(mesh.positions[order], mesh.colors[order], mesh.normals[order])


@_mistake("program", "back-faces-drawn",
          "the back faces are drawn instead of the front ones: front faces culled, or the winding reversed",
          "glCullFace(GL_BACK) with glFrontFace(GL_CCW), and triangles wound counter-clockwise")
def _back_faces(scene):
    if not (scene.cull_back_faces and scene.draws):
        return None
    flipped = {}  # id(mesh) -> reversed mesh: the roll draws one mesh 400 times
    for d in scene.draws:
        if id(d.mesh) not in flipped:
            flipped[id(d.mesh)] = _reversed_winding(d.mesh)
    return scene.replace(draws=[dataclasses.replace(d, mesh=flipped[id(d.mesh)]) for d in scene.draws])


@_mistake("program", "depth-test-off", "the depth test is off", "glEnable(GL_DEPTH_TEST)")
def _depth_off(scene):
    return scene.replace(depth_test=False) if scene.depth_test and scene.draws else None


@_mistake("program", "depth-hides-everything",
          "no fragment passes the depth test: glDepthFunc(GL_GREATER), or the depth buffer not cleared",
          "glDepthFunc(GL_LESS), and glClear(GL_COLOR_BUFFER_BIT | GL_DEPTH_BUFFER_BIT) every frame")
def _depth_hides_all(scene):
    # GL_GREATER against a depth cleared to 1, or GL_LESS against the last frame's depth
    # (or a buffer holding 0): nothing is drawn
    return scene.replace(draws=()) if scene.depth_test and scene.draws else None


@_mistake("program", "aspect-inverted", "the projection's aspect ratio is inverted (height / width)",
          "make_perspective_projection(fov, width / height, near, far)")
def _aspect_inverted(scene):
    aspect = scene.width / scene.height
    if aspect == 1 or not scene.draws:
        return None
    # a perspective matrix's x scale is f / aspect: with 1 / aspect it is aspect**2 times larger
    fix = np.diag([aspect * aspect, 1.0, 1.0, 1.0]).astype(np.float32)
    return scene.replace(projection=fix @ scene.projection_matrix)


@_mistake("program", "clear-not-encoded", "the clear colour is not sRGB-encoded (GL_FRAMEBUFFER_SRGB off for the clear)",
          "glEnable(GL_FRAMEBUFFER_SRGB) before glClear")
def _clear_linear(scene):
    if not scene.srgb:
        return None
    # the clear value whose sRGB code is the unencoded code of the clear colour
    clear = output.srgb_to_linear(output.clamp01(scene.clear_color)).astype(np.float32)
    return scene.replace(clear_color=clear)


# ---- the diagnosis ------------------------------------------------------------------------


@dataclass
class Finding:
    """One tested mistake.

    leftover : int or None -- pixels still unexplained with the mistake assumed (None: a
        file finding, which cannot be re-checked pixel by pixel)
    checked : str -- ``"full"`` (bounds of the mistaken image), ``"screened"`` (its colour
        alone; an estimate from above), ``"file"`` or ``"warning"``
    detail : str -- e.g. what the file holds
    """

    mistake: Mistake
    leftover: int | None
    checked: str
    detail: str = ""

    def share(self, unexplained: int) -> float | None:
        """Share of the unexplained pixels this mistake explains (None for a file finding)."""
        if self.leftover is None:
            return None
        return max(0.0, 1.0 - self.leftover / unexplained) if unexplained else 0.0

    def line(self, unexplained: int) -> str:
        m = self.mistake
        detail = f" ({self.detail})" if self.detail else ""
        if self.leftover is None:
            prefix = "likely cause" if unexplained and m.kind == "file" else "warning"
            return f"{prefix}: {m.cause}{detail}: {m.fix}"
        share = math.floor(1000 * self.share(unexplained)) / 10  # never round up to 100 %
        return f"likely cause: {m.cause}{detail}: {m.fix}; explains {share:.1f} % of unexplained pixels"

    def to_dict(self, unexplained: int) -> dict:
        return {"mistake": self.mistake.name, "kind": self.mistake.kind, "cause": self.mistake.cause,
                "fix": self.mistake.fix, "detail": self.detail, "leftover": self.leftover,
                "share": self.share(unexplained), "checked": self.checked}


@dataclass
class Diagnosis:
    """What :func:`diagnose` found.

    unexplained : int -- unexplained pixels of the cross-check
    likely : list of Finding -- the reported ones, file findings first, then best first
    tested : list of Finding -- every mistake that applied, as far as it was checked
    seconds : float -- what the diagnosis cost
    programs_tested : bool -- False where image mistakes (one or two) explained the
        differences first, or nothing was unexplained: then no program mistake was rendered
    """

    unexplained: int
    likely: list
    tested: list = field(default_factory=list)
    seconds: float = 0.0
    programs_tested: bool = False

    def lines(self) -> list[str]:
        out = [f.line(self.unexplained) for f in self.likely]
        if self.unexplained and not any(f.leftover is not None for f in self.likely):
            kinds = [("+" in f.mistake.name, f.mistake.kind) for f in self.tested if f.leftover is not None]
            other = " other" if self.likely and self.likely[0].checked == "file" else ""
            out.append(f"no{other} known mistake explains the differences (tested: {kinds.count((False, 'image'))} image "
                       f"mistakes, {kinds.count((True, 'image'))} pairs of them, {kinds.count((False, 'program'))} "
                       "program mistakes that apply here)")
        return out

    def to_dict(self) -> dict:
        return {"unexplained": self.unexplained, "likely": [f.to_dict(self.unexplained) for f in self.likely],
                "tested": [f.to_dict(self.unexplained) for f in self.tested], "seconds": self.seconds,
                "programs_tested": self.programs_tested,
                "report_leftover": REPORT_LEFTOVER, "lines": self.lines()}

    def html(self) -> str:
        """An HTML section for the cross-check report."""
        items = "".join(f"<li>{html.escape(s)}</li>" for s in self.lines()) or "<li>nothing to explain</li>"
        rows = "".join(
            f"<tr><td>{html.escape(f.mistake.name)}</td><td>{f.checked}</td>"
            f"<td>{'' if f.leftover is None else f'{f.leftover:,}'}</td></tr>" for f in self.tested)
        skipped = "" if self.programs_tested or not self.unexplained else (
            "<p>Program mistakes were not rendered: image mistakes explain the differences.</p>")
        return (f"<h2>Diagnosis</h2><ul class=diagnosis>{items}</ul>"
                f"<details><summary>every mistake tested ({self.seconds:.1f} s; reported where at most "
                f"{100 * REPORT_LEFTOVER:g} % of the {self.unexplained:,} unexplained pixels stay unexplained)</summary>"
                f"<table><tr><th>mistake</th><th>checked</th><th>still unexplained</th></tr>{rows}</table>{skipped}</details>")


def _screen(other, reference, admitted, mistaken) -> int:
    """Pixels a mistaken render's colour leaves unexplained, estimated from above: where it
    equals the reference, the reference's verdict stands; elsewhere it must be within one
    code of ``other`` ((H, W, 3) int16; the rest (H, W, 3) uint8, ``admitted`` (H, W) bool)."""
    differs = np.any(mistaken != reference, axis=2)
    where = np.nonzero(differs)  # usually a small part of the frame: only there is colour compared
    far = np.abs(mistaken[where].astype(np.int16) - other[where]).max(axis=1) > 1
    return int((~admitted & ~differs).sum()) + int(far.sum())


def diagnose(scene: Scene, result, facts: ImageFacts | None = None, backend: str = "auto") -> Diagnosis:
    """Test every known mistake against a failed cross-check.

    Parameters
    ----------
    scene : Scene -- what the image should show
    result : CrosscheckResult -- :func:`softraster.crosscheck.crosscheck` of the image
    facts : ImageFacts, optional -- the file's format and alpha (:func:`load_image_with_facts`)
    backend : str -- renders the program mistakes and their bounds: ``"numpy"``, ``"numba"``
        (the same bits, faster, after a one-time compile) or ``"auto"``: numba from
        :data:`NUMBA_TRIANGLES` on

    Returns
    -------
    Diagnosis
        Every mistake that applies and leaves a trace, re-checked; the likely ones first.
        Nothing is re-checked when nothing is unexplained (only the file is looked at).
    """
    from .crosscheck import UNEXPLAINED

    t0 = time.perf_counter()
    if backend == "auto":
        backend = "numba" if scene.triangle_count >= NUMBA_TRIANGLES else "numpy"
    evidence = _Evidence(scene, facts or ImageFacts())
    other = result.other.astype(np.int16)
    admitted = result.classes != UNEXPLAINED
    unexplained = int((~admitted).sum())
    tested, programs_tested = [], False
    for m in MISTAKES.values():
        if m.kind in ("file", "warning"):
            detail = m.apply(evidence)
            if detail is not None:
                tested.append(Finding(m, None, m.kind, detail))

    def explained() -> bool:
        return any(f.checked == "full" and f.leftover <= REPORT_LEFTOVER * unexplained for f in tested)

    # cheapest first: each stage only where the ones before explain nothing
    if unexplained:
        tested += _image_findings(result, other, evidence, [m for m in MISTAKES.values() if m.kind == "image"])
    if unexplained and not explained():
        tested += _image_findings(result, other, evidence, _image_pairs())
    if unexplained and not explained():
        programs_tested = True
        tested += _program_findings(scene, result, other, admitted, backend)
    likely = [f for f in tested if f.checked == "file"]
    likely += sorted((f for f in tested if f.checked == "full" and f.leftover <= REPORT_LEFTOVER * unexplained),
                     key=lambda f: f.leftover)  # stable: ties in the order tested
    likely += [f for f in tested if f.checked == "warning"]
    return Diagnosis(unexplained, likely, tested, time.perf_counter() - t0, programs_tested)


def _image_findings(result, other, evidence, mistakes) -> list:
    """Re-check ``other`` ((H, W, 3) int16) against the bounds each image mistake makes of the reference's."""
    found = []
    for m in mistakes:
        bounds = m.apply(result.tolerance.lower, result.tolerance.upper, evidence)
        if bounds is not None:
            ok = np.all((other >= bounds[0]) & (other <= bounds[1]), axis=2)
            found.append(Finding(m, int((~ok).sum()), "full"))
    return found


#: image mistakes that exclude each other
_EXCLUSIVE = ({"srgb-missing", "srgb-twice"}, {"shifted-right", "shifted-left"}, {"shifted-down", "shifted-up"})


def _image_pairs():
    """Two image mistakes at once (rows flipped and BGR: glReadPixels with GL_BGR, unflipped)."""
    singles = [m for m in MISTAKES.values() if m.kind == "image"]
    for i, a in enumerate(singles):
        for b in singles[i + 1:]:
            if not any({a.name, b.name} <= group for group in _EXCLUSIVE):
                yield _both(a, b)


def _both(a: Mistake, b: Mistake) -> Mistake:
    def apply(lower, upper, evidence):  # (the image mistakes commute: their order does not matter)
        first = a.apply(lower, upper, evidence)
        return None if first is None else b.apply(*first, evidence)

    return Mistake(f"{a.name}+{b.name}", "image", f"{a.cause}, and {b.cause}", f"{a.fix}; and {b.fix}", apply)


def _program_findings(scene, result, other, admitted, backend) -> list:
    """Render each program mistake, screen it, and re-check the best few with full bounds."""
    from .render import bounds, render

    unexplained = int((~admitted).sum())
    screened = []
    for m in MISTAKES.values():
        mistaken = m.apply(scene) if m.kind == "program" else None
        color = None if mistaken is None else render(mistaken, backend).color
        if color is not None and not np.array_equal(color, result.reference.color):  # else: no trace here
            screened.append((_screen(other, result.reference.color, admitted, color), m, mistaken))
    screened.sort(key=lambda s: s[0])
    found = []
    for rank, (estimate, m, mistaken) in enumerate(screened):
        if rank < FULL_CHECKS and estimate <= SCREEN_LEFTOVER * unexplained:
            tol = bounds(mistaken, backend, result.tolerance.subpixel_bits)
            found.append(Finding(m, int((~tol.admits(result.other)).sum()), "full"))
        else:
            found.append(Finding(m, estimate, "screened"))
    return found
