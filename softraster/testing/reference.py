"""``assert_matches_reference``: one line in a user's test suite to check a GPU's picture.

The pieces are shared with the pytest plugin (:mod:`softraster.testing.plugin`): what the
scene argument names (:func:`resolve_scene`), what the image argument holds
(:func:`image_under_test`), the steps of one check (:func:`prepare_check`, and the methods
of the :class:`ImageCheck` it returns: cross-check, diagnose and report, the failure), the
failure (:class:`ReferenceMismatch`, its message from :func:`failure_message`). Inside a
pytest session with the plugin (installed with softraster), ``assert_matches_reference``
goes through the session: it uses the stored references, writes its report into the
session's results folder and appears in the summary.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..crosscheck import UNEXPLAINED, CrosscheckResult
from ..scene import Scene

if TYPE_CHECKING:  # (the diagnosis is imported when a check needs it)
    from ..diagnose import ImageFacts

ORIGINS = ("upper", "lower")

#: the sessions of the pytest plugin now running, innermost last (pytester nests them)
_SESSIONS: list = []


class ReferenceMismatch(AssertionError):
    """The image is not a correct rendering of the scene; ``str()`` has the counts and the report."""

    def __init__(self, message: str, result: CrosscheckResult, report: Path | None):
        super().__init__(message)
        self.result, self.report = result, report


def resolve_scene(scene, width: int | None = None, height: int | None = None, mode: str | None = None) -> tuple[str, Scene]:
    """``(label, Scene)`` for a ``Scene``, a figure view name (``"fig2-top"``) or a scene file path.

    ``width``, ``height`` (the projection's aspect follows) and ``mode`` (``"indexed"`` or
    ``"soup"``) apply to figure names and scene files, as the CLI's options do; a ``Scene``
    is taken as it is. The label names the scene in messages: the figure name, the file
    as given, or ``"Scene"``.
    """
    from ..figures import FIGURES, SHEETS, sized_figure

    if isinstance(scene, Scene):
        if (width, height, mode) != (None, None, None):
            raise TypeError("width, height and mode apply to a figure name or a scene file; "
                            "for a Scene use scene.replace(width=..., height=...)")
        return "Scene", scene
    if not isinstance(scene, (str, Path)):
        raise TypeError(f"scene: expected a Scene, a figure name or a scene file path, got {type(scene).__name__}")
    name = str(scene)
    if name in FIGURES:
        return name, sized_figure(name, width, height, mode)
    if name in SHEETS:
        views = ", ".join(v for row in SHEETS[name] for v in row)
        raise ValueError(f"{name!r} is a sheet of several views; check one view at a time: {views}")
    path = Path(scene)
    if path.suffix.lower() == ".toml" or path.is_file():
        from ..scenefile import load_scene_file

        return name, load_scene_file(path, width=width, height=height, mode=mode)
    close = difflib.get_close_matches(name, list(FIGURES), n=1, cutoff=0.6)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    raise ValueError(f"unknown scene {name!r}{hint}: not a figure view ('softraster scenes' lists them) "
                     "or a scene file")


def image_under_test(image, origin: str = "upper") -> tuple[str, np.ndarray, ImageFacts | None]:
    """``(name, (H, W, 3) uint8, facts)``: the picture to check, row 0 at the top, and what its
    file says beyond the pixels (:class:`~softraster.diagnose.ImageFacts`; None for an array).

    Parameters
    ----------
    image : (H, W, 3) or (H, W, 4) uint8 array, or a path to a PNG (or ``.npy``)
        An alpha channel must be opaque (255) everywhere and is then dropped: a GL readback
        with ``GL_RGBA`` carries one. Where it is not, the error names the first such pixel.
    origin : {"upper", "lower"}
        Where row 0 of ``image`` is: ``"upper"`` (images, PNGs) or ``"lower"``
        (``glReadPixels`` output, which starts at the bottom row): flipped here.
    """
    from ..diagnose import load_image_with_facts

    if origin not in ORIGINS:
        raise ValueError(f"origin: expected 'upper' (row 0 at the top) or 'lower' (glReadPixels' bottom-up rows), got {origin!r}")
    if isinstance(image, (str, Path)):
        name, (rgb, facts) = str(image), load_image_with_facts(image)
        alpha = facts.alpha
    else:
        name, arr, facts = "image", np.asarray(image), None
        if arr.dtype != np.uint8:
            raise ValueError(f"image: expected uint8 pixels, got dtype {arr.dtype} with shape {arr.shape} "
                             "(convert a float readback with np.round(x * 255).astype(np.uint8))")
        if arr.ndim != 3 or arr.shape[2] not in (3, 4) or 0 in arr.shape[:2]:
            raise ValueError(f"image: expected shape (H, W, 3) or (H, W, 4), got {arr.shape}")
        rgb, alpha = arr[:, :, :3], (arr[:, :, 3] if arr.shape[2] == 4 else None)
    if origin == "lower":
        rgb, alpha = rgb[::-1], (None if alpha is None else alpha[::-1])
    if alpha is not None:
        transparent = alpha != 255
        if transparent.any():
            y, x = np.unravel_index(int(np.argmax(transparent)), transparent.shape)
            where = f" (array row {alpha.shape[0] - 1 - y} of the bottom-up input)" if origin == "lower" else ""
            raise ValueError(
                f"{name}: alpha is not opaque at pixel x={x}, y={y}{where}, alpha {int(alpha[y, x])} "
                f"({int(transparent.sum()):,} such pixels, row 0 at the top); softraster checks the colour of an opaque "
                "framebuffer: read back GL_RGB, or clear and draw with alpha 1"
            )
    return name, np.ascontiguousarray(rgb), facts


def scene_name(label: str) -> str:
    """What ``softraster explain`` takes for the scene of ``label`` (the report's pixel histories)."""
    return "SCENE" if label == "Scene" else label


def check_size(image: np.ndarray, scene: Scene, label: str) -> None:
    """Refuse, before any rendering, an image that is not the scene's size (saying what checks it)."""
    from ..diagnose import size_mismatch

    how = "scene.replace(width={w}, height={h})" if label == "Scene" else "width={w}, height={h}"
    mismatch = size_mismatch(scene, image.shape, how=how)
    if mismatch:
        raise ValueError(f"{label}: {mismatch}")


def likely_causes(result: CrosscheckResult, scene: Scene, facts: ImageFacts | None = None) -> list[str]:
    """Diagnose a failed check (:func:`softraster.diagnose.diagnose`): sets ``result.diagnosis``
    (the report shows it) and returns its lines, the likely mistakes first (``likely cause:
    the image is upside down ...``), or the line saying that no known mistake explains it.
    ``facts``, those of an image file (:func:`image_under_test`), let the diagnosis look at
    the file too (a JPEG)."""
    from ..diagnose import diagnose

    result.diagnosis = diagnose(scene, result, facts)
    return result.diagnosis.lines()


def failure_message(label: str, result: CrosscheckResult, report: Path | None, causes=()) -> str:
    """What a failed check says: one line of verdict, the counts, the diagnosis' lines, the report."""
    ys, xs = np.nonzero(result.classes == UNEXPLAINED)
    first = f"; first at x={int(xs[0])}, y={int(ys[0])}" if len(xs) else ""
    lines = [f"{label} ({result.classes.shape[1]}x{result.classes.shape[0]}): "
             f"{result.unexplained:,} pixels no correct implementation produces{first}",
             result.summary()]
    lines += causes
    if report is not None:
        lines.append(f"report: {report}")
    return "\n".join(lines)


def render_reference(scene: Scene, subpixel_bits: int, backend: str = "numba"):
    """The reference frame of ``scene`` with its bounds (``frame.tolerance``), by ``backend``:
    ``"numba"`` (the same bits as the NumPy definition, compiled) or ``"numpy"`` (the definition)."""
    from ..render import render  # looked up at each call, so that a test can count the calls

    return render(scene, backend, tolerance=subpixel_bits)


@dataclass
class ImageCheck:
    """One check's scene and picture, resolved and of one size (:func:`prepare_check`): the
    steps every check takes, in and outside a pytest session, are its methods."""

    label: str
    scene: Scene
    image_name: str
    image: np.ndarray  # (H, W, 3) uint8, row 0 at the top
    facts: ImageFacts | None  # what the image's file says, None for an array

    def crosscheck(self, reference, subpixel_bits: int) -> CrosscheckResult:
        """The image against ``reference`` (a frame with ``tolerance``: rendered or stored)."""
        from ..crosscheck import crosscheck

        return crosscheck(self.scene, self.image, other_name=self.image_name, subpixel_bits=subpixel_bits,
                          reference=reference, tolerance=reference.tolerance, scene_name=scene_name(self.label))

    def report(self, result: CrosscheckResult, folder: Path) -> tuple[Path, list[str]]:
        """Diagnose a failed check and write its report into ``folder``: ``(index.html, the diagnosis' lines)``."""
        from ..crosscheck import write_report

        causes = likely_causes(result, self.scene, self.facts)
        return write_report(result, folder, overwrite=True), causes

    def mismatch(self, result: CrosscheckResult, report: Path | None, causes) -> ReferenceMismatch:
        """The failure to raise, its message from :func:`failure_message`."""
        return ReferenceMismatch(failure_message(self.label, result, report, causes), result, report)


def prepare_check(image, scene, origin: str = "upper", width: int | None = None, height: int | None = None,
                  mode: str | None = None) -> ImageCheck:
    """Resolve ``scene`` (:func:`resolve_scene`) and ``image`` (:func:`image_under_test`); refuse,
    before anything renders, an image that is not the scene's size (:func:`check_size`)."""
    label, scene = resolve_scene(scene, width, height, mode)
    image_name, pixels, facts = image_under_test(image, origin)
    check_size(pixels, scene, label)
    return ImageCheck(label, scene, image_name, pixels, facts)


def assert_matches_reference(image, scene, subpixel_bits: int = 8, report_dir=None, max_unexplained: int = 0, *,
                             origin: str = "upper", name: str | None = None, width: int | None = None,
                             height: int | None = None, mode: str | None = None) -> CrosscheckResult:
    """Fail unless ``image`` is a correct rendering of ``scene``.

    Parameters
    ----------
    image : (H, W, 3) or (H, W, 4) uint8 array, or a path to a PNG / ``.npy``
        The picture under test; an alpha channel must be opaque (see :func:`image_under_test`).
    scene : Scene, figure view name (``"fig2-top"``) or scene file path (``.toml``)
        What it should show; rendered by the reference (or read from a stored reference
        in a pytest session, see :mod:`softraster.testing.plugin`).
    subpixel_bits : int
        Sub-pixel precision of the implementation under test (8 on most GPUs, 4 on some).
    report_dir : path, optional
        Where to write the HTML report when the check fails. Default: in a pytest session,
        a subfolder of its results folder; otherwise ``./crosscheck-LABEL`` (as the CLI).
    max_unexplained : int
        Unexplained pixels to tolerate (0: every difference must be explainable).
    origin : {"upper", "lower"}
        ``"lower"`` for ``glReadPixels`` output (row 0 at the bottom).
    name : str, optional
        In a pytest session, tells several checks in one test apart (their stored references).
    width, height, mode
        For a figure name or scene file: the size and ``"indexed"`` / ``"soup"``.

    Returns the :class:`~softraster.crosscheck.CrosscheckResult` when it passes; raises
    :class:`ReferenceMismatch` (an ``AssertionError``) with the counts, the likely mistakes
    (:mod:`softraster.diagnose`) and the report's path when it does not; ``ValueError`` for an
    unusable image or scene.
    """
    __tracebackhide__ = True
    if _SESSIONS and _SESSIONS[-1].current is not None:
        return _SESSIONS[-1].check(image, scene, name=name, origin=origin, subpixel_bits=subpixel_bits,
                                   max_unexplained=max_unexplained, report_dir=report_dir, width=width,
                                   height=height, mode=mode)
    check = prepare_check(image, scene, origin, width, height, mode)
    result = check.crosscheck(render_reference(check.scene, subpixel_bits), subpixel_bits)
    if result.unexplained > max_unexplained:
        folder = Path(report_dir) if report_dir is not None else Path(f"crosscheck-{Path(check.label).stem}")
        raise check.mismatch(result, *check.report(result, folder))
    return result
