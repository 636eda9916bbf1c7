"""Stored references: the reference image and its bounds on disk, so a suite need not re-render.

One check's baseline is two files with a common stem::

    STEM.png    the reference's framebuffer, (H, W, 3) uint8 sRGB, row 0 at the top
    STEM.npz    compressed: lower, upper (H, W, 3) uint8 (the admissible colours), reason
                (H, W) uint8 (why a pixel admits more), covered (H, W) bool, and meta, a JSON
                string: the scene's content hash, the softraster version, the hash of the
                reference's code (:data:`REFERENCE_CODE`), the sub-pixel bits of the
                bounds, the scene's label, the renderer, the size and the SHA-256 of the
                PNG's pixels

A stored reference is *used* only while the scene's hash, the softraster version, the
reference's code and the sub-pixel bits all match and the PNG still holds the pixels it was written with; otherwise
:func:`load_baseline` says why it is stale (:func:`current_baseline`: as a value), and the caller renders
afresh.
"""

from __future__ import annotations

import functools
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..tolerance import Tolerance

#: Bumped when the files' layout changes; an older baseline is then stale.
BASELINE_FORMAT = 1
#: The modules that make a reference and its bounds (relative to the package): a stored
#: reference records their hash, so a change of the pipeline or the tolerance model between
#: two releases (a development checkout) makes it stale as a new version does. The Numba
#: backend's files are among them: it renders and bounds references by default; so are the
#: backend table (``backends/__init__.py``: which module renders) and ``frame.py`` (the
#: covered pixels a reference stores are ``Frame.covered``).
REFERENCE_CODE = ("pipeline", "tolerance.py", "variants.py", "render.py", "frame.py", "backends/__init__.py",
                  "backends/numpy_backend.py", "backends/numba_backend.py", "backends/numba_kernels.py",
                  "backends/numba_tolerance.py", "backends/numba_tolerance_kernels.py", "backends/numba_bounds_shade.py",
                  "backends/numba_cache.py", "backends/numba_passes.py", "scene.py", "vmlib.py", "mesh.py")
#: The package's other modules that rendering a reference loads, none of which shapes it: the
#: package's imports (``__init__.py``: the API; comparison, cross-check, explain, file and
#: message helpers it imports but a render does not call), the figures and assets (the scene's
#: content, meshes included, is hashed as the scene), the testing package (it asks for the
#: render). ``tests/test_plugin.py`` checks that every module a reference's rendering loads is
#: in one of the two lists.
NOT_REFERENCE_CODE = ("__init__.py", "assets.py", "compare.py", "crosscheck.py", "errors.py", "explain.py",
                      "figures.py", "fileio.py", "testing", "wording.py")


@functools.lru_cache(maxsize=1)
def reference_code_sha256() -> str:
    """SHA-256 of the source of :data:`REFERENCE_CODE` (files in name order)."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for name in REFERENCE_CODE:
        path = root / name
        for f in sorted(path.rglob("*.py")) if path.is_dir() else [path]:
            if f.is_file():
                h.update(f.relative_to(root).as_posix().encode() + b"\0" + f.read_bytes())
    return h.hexdigest()


@dataclass
class StoredReference:
    """A reference read back from a baseline, in the shape :func:`~softraster.crosscheck.crosscheck` takes.

    color : (H, W, 3) uint8 -- the reference's picture
    covered : (H, W) bool -- pixels some triangle wrote
    renderer : str -- who rendered it, as the report names it
    tolerance : Tolerance -- the stored bounds
    meta : dict -- the baseline's metadata (see the module docstring)
    """

    color: np.ndarray
    covered: np.ndarray
    renderer: str
    tolerance: Tolerance
    meta: dict


def baseline_files(stem) -> tuple[Path, Path]:
    """``(STEM.png, STEM.npz)``."""
    stem = Path(stem)
    return stem.with_name(stem.name + ".png"), stem.with_name(stem.name + ".npz")


def _pixels_sha256(color: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(color, dtype=np.uint8).tobytes()).hexdigest()


def bounds_npz(color, covered, tolerance: Tolerance, *, scene_hash: str, version: str, label: str,
               renderer: str) -> bytes:
    """The bytes of a baseline's ``STEM.npz`` (see the module docstring): the same bytes for
    the same reference (no time stamps), so a batch corpus can record their hash."""
    from ..fileio import npz_bytes

    meta = {
        "format": BASELINE_FORMAT, "scene_hash": scene_hash, "softraster_version": version,
        "subpixel_bits": int(tolerance.subpixel_bits), "label": label, "renderer": renderer,
        "width": int(color.shape[1]), "height": int(color.shape[0]), "pixels_sha256": _pixels_sha256(color),
        "reference_code_sha256": reference_code_sha256(),
    }
    return npz_bytes({"lower": tolerance.lower, "upper": tolerance.upper, "reason": tolerance.reason,
                      "covered": np.asarray(covered, dtype=bool), "meta": np.array(json.dumps(meta, sort_keys=True))})


def save_baseline(stem, color, covered, tolerance: Tolerance, *, scene_hash: str, version: str, label: str,
                  renderer: str) -> tuple[Path, Path]:
    """Write the baseline files of ``stem`` (folders made as needed, each file atomically).

    ``color`` (H, W, 3) uint8 and ``covered`` (H, W) bool are the reference's
    (``Frame.color``, ``Frame.covered``); ``tolerance`` its bounds. Returns the two paths.
    """
    from ..fileio import write_bytes_atomic
    from ..images import save_png

    png, npz = baseline_files(stem)
    png.parent.mkdir(parents=True, exist_ok=True)
    data = bounds_npz(color, covered, tolerance, scene_hash=scene_hash, version=version, label=label, renderer=renderer)
    # the npz (with the hash) last: a baseline interrupted between the two files is stale
    save_png(png, color, overwrite=True)
    write_bytes_atomic(npz, data)  # the same bytes when regenerated unchanged
    return png, npz


class StaleBaseline(Exception):
    """A baseline exists but does not describe this scene any more; ``str()`` says why."""


def current_baseline(stem, *, scene_hash: str, subpixel_bits: int) -> tuple[StoredReference | None, str | None]:
    """:func:`load_baseline` for this softraster version, as its users read it:
    ``(stored, None)`` where an up-to-date reference is stored, ``(None, why)`` where the
    stored one is stale (:class:`StaleBaseline`'s message), ``(None, None)`` where none is."""
    from .. import __version__

    try:
        return load_baseline(stem, scene_hash=scene_hash, version=__version__, subpixel_bits=subpixel_bits), None
    except StaleBaseline as exc:
        return None, str(exc)


def load_baseline(stem, *, scene_hash: str, version: str, subpixel_bits: int) -> StoredReference | None:
    """The stored reference of ``stem``, or ``None`` where there is none.

    Raises :class:`StaleBaseline` (saying what differs) when the files exist but were made
    for another scene, another softraster version or other sub-pixel bits, or were changed
    or damaged since.
    """
    from ..compare import load_image

    png, npz = baseline_files(stem)
    if not png.exists() and not npz.exists():
        return None
    if not (png.is_file() and npz.is_file()):
        raise StaleBaseline(f"only one of {png.name} and {npz.name} exists")
    try:
        with np.load(npz, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            why = _stale_reason(meta, scene_hash, version, subpixel_bits)
            if why:
                raise StaleBaseline(why)
            arrays = {k: data[k] for k in ("lower", "upper", "reason", "covered")}
    except StaleBaseline:
        raise
    except (OSError, ValueError, KeyError, EOFError, TypeError) as exc:
        raise StaleBaseline(f"{npz.name} is not a readable baseline ({exc})") from None
    try:
        color = load_image(png)
    except ValueError as exc:
        raise StaleBaseline(str(exc)) from None
    if _pixels_sha256(color) != meta.get("pixels_sha256"):
        raise StaleBaseline(f"{png.name} was changed after it was stored (its pixels no longer match the recorded hash)")
    shape = color.shape
    if (arrays["lower"].shape != shape or arrays["upper"].shape != shape or arrays["reason"].shape != shape[:2]
            or arrays["covered"].shape != shape[:2]):
        raise StaleBaseline(f"{npz.name}: the bounds are not the size of {png.name}")
    tolerance = Tolerance(arrays["lower"], arrays["upper"], arrays["reason"], int(meta["subpixel_bits"]))
    return StoredReference(color, arrays["covered"].astype(bool), str(meta.get("renderer", "stored reference")),
                           tolerance, meta)


def _stale_reason(meta: dict, scene_hash: str, version: str, subpixel_bits: int) -> str:
    if meta.get("format") != BASELINE_FORMAT:
        return f"it has baseline format {meta.get('format')!r}, this softraster writes {BASELINE_FORMAT}"
    if meta.get("scene_hash") != scene_hash:
        return (f"the scene changed (stored hash {str(meta.get('scene_hash'))[:12]}..., "
                f"the scene's is {scene_hash[:12]}...)")
    if meta.get("softraster_version") != version:
        return f"it was made by softraster {meta.get('softraster_version')}, this is {version}"
    if meta.get("reference_code_sha256") != reference_code_sha256():
        return ("the reference's code changed since it was stored (softraster's pipeline or tolerance model, "
                "within one version)")
    if meta.get("subpixel_bits") != subpixel_bits:
        return f"its bounds are for {meta.get('subpixel_bits')} sub-pixel bits, the check asks for {subpixel_bits}"
    return ""
