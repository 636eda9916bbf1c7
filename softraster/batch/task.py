"""The one task function of a batch, run on a worker: an entry's scene -> its files' bytes.

Both executors (local processes, ``dask.distributed``) call :func:`render_entry` or
:func:`check_entry` with the same arguments; what they return travels back to the client,
which alone writes files. So workers need no shared file system, and a local run and a
cluster run give the same bytes.

A worker receives the **bases** once: a dict ``Entry.source -> Base``, the scene of each
(scene, size, mode) before the entry's orbit and shading overrides. A figure's base is
its recipe and is built on the worker (the Armadillo is read from the installed package
once per worker process); a scene file's base is the ``Scene`` the client loaded (its
meshes travel with it once). The built scene stays in the worker's memory and every entry
of that source reuses it, as every render reuses the worker's compiled Numba kernels.
"""

from __future__ import annotations

import io
import threading
import time
import warnings
from dataclasses import dataclass

import numpy as np

from ..errors import ImageFormatError, SceneError
from ..scene import AngleWarning, Draw, OrbitCamera, Scene

#: Renders in one worker process take turns: Numba's default threading layer must not be
#: entered from two threads at once, and a Dask worker may run several task threads.
_RENDER_LOCK = threading.Lock()


class Base:
    """The scene of one ``Entry.source``, built where it is used and then kept."""

    def __init__(self, figure: tuple | None = None, scene: Scene | None = None):
        self.figure, self._scene = figure, scene

    def scene(self) -> Scene:
        if self._scene is None:
            from ..figures import sized_figure

            self._scene = sized_figure(*self.figure)
        return self._scene

    def __getstate__(self):  # a figure travels as its recipe, never as its meshes
        return {"figure": self.figure, "_scene": None if self.figure else self._scene}


def load_base(entry) -> Base:
    """The client's ``Base`` of ``entry.source`` (a scene file is read and checked here)."""
    name, width, height, mode = entry.source
    if entry.path is None:
        return Base(figure=entry.source)
    from ..scenefile import load_scene_file

    return Base(scene=load_scene_file(entry.path, width=width, height=height, mode=mode))


def entry_scene(base: Scene, entry) -> Scene:
    """``base`` with ``entry``'s orbit (``phi``, ``theta``, ``radius``) and shading applied."""
    p = entry.parameters
    orbit = {k: p[k] for k in ("phi", "theta", "radius") if k in p}
    orbit.update({k.removesuffix("_degrees"): float(np.radians(p[k])) for k in ("phi_degrees", "theta_degrees") if k in p})
    changes = {}
    if orbit:
        if not isinstance(base.camera, OrbitCamera):
            raise SceneError(f"entry {entry.id}: {entry.scene} has a camera matrix, so "
                             f"{', '.join(k for k in p if k.startswith(('phi', 'theta', 'radius')))} cannot orbit it")
        cam = base.camera
        with warnings.catch_warnings():  # radians were checked in the manifest; degrees beyond a turn are as written
            warnings.simplefilter("ignore", AngleWarning)
            changes["camera"] = OrbitCamera(orbit.get("phi", cam.phi), orbit.get("theta", cam.theta), orbit.get("radius", cam.radius))
    if "shading" in p:
        changes["draws"] = [Draw(d.mesh, d.model2world, p["shading"]) for d in base.draws]
    return base.replace(**changes) if changes else base


@dataclass
class Options:
    """How a batch renders: ``backend`` ("numba" or "numpy"), ``bounds`` (also the per-pixel
    admissible bounds), ``subpixel_bits`` (of the implementation the bounds admit)."""

    backend: str = "numba"
    bounds: bool = False
    subpixel_bits: int = 8


@dataclass
class Rendered:
    """What a worker sends back for one entry: ``files`` kind -> bytes ("png", "bounds")."""

    id: str
    files: dict
    renderer: str
    seconds: float


def png_bytes(image: np.ndarray) -> bytes:
    """``(H, W, 3) uint8`` -> PNG bytes (Pillow's defaults: equal images give equal bytes)."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(image)).save(buf, format="PNG")
    return buf.getvalue()


def _set_threads(threads: int | None) -> None:
    if threads:
        import numba

        numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))


def render_entry(bases: dict, entry, options: Options, scene_hash: str, threads: int | None = None) -> Rendered:
    """Render one entry on a worker; return its PNG (and bounds) as bytes.

    The bounds are a stored reference's ``.npz`` (:func:`softraster.testing.baseline.bounds_npz`,
    recording ``scene_hash``), so ``<id>.png`` and ``<id>.npz`` are a baseline the pytest
    plugin and ``batch --against --corpus`` load.
    """
    from .. import __version__
    from ..render import render

    with _RENDER_LOCK:
        t0 = time.perf_counter()
        scene = entry_scene(bases[entry.source].scene(), entry)
        if options.backend == "numba":
            _set_threads(threads)
        frame = render(scene, options.backend, tolerance=options.subpixel_bits if options.bounds else False)
        files = {"png": png_bytes(frame.color)}
        if options.bounds:
            from ..testing.baseline import bounds_npz

            files["bounds"] = bounds_npz(frame.color, frame.covered, frame.tolerance, scene_hash=scene_hash,
                                         version=__version__, label=entry.id, renderer=frame.renderer)
        return Rendered(entry.id, files, frame.renderer, time.perf_counter() - t0)


@dataclass
class Checked:
    """A worker's verdict on one entry's image: the counts, and the whole result if it failed."""

    id: str
    counts: dict
    ok: bool
    loose_fraction: float
    summary: str  # (the decoder's message, for an image that is unreadable)
    result: object = None  # CrosscheckResult of a failing entry (for its report), else None
    unreadable: bool = False  # the image's header passed the client's checks, but its pixels did not decode


def decode_png(data: bytes, name: str) -> np.ndarray:
    """PNG bytes -> ``(H, W, 3) uint8`` (alpha dropped), checked as ``compare.load_image`` checks a file."""
    from ..compare import decode_image

    return np.ascontiguousarray(decode_image(data, name))


def check_entry(bases: dict, entry, image_png: bytes, image_name: str, options: Options, stored=None,
                threads: int | None = None) -> Checked:
    """Cross-check one entry's image (PNG bytes) against the reference, on a worker.

    ``stored`` (a :class:`~softraster.testing.baseline.StoredReference`, from a corpus rendered
    with bounds) is used instead of rendering the reference and its bounds.
    """
    from ..crosscheck import crosscheck

    try:  # the one decode of the image: the client checked only its header
        image = decode_png(image_png, image_name)
    except ImageFormatError as exc:
        return Checked(entry.id, {}, False, 0.0, str(exc), unreadable=True)
    with _RENDER_LOCK:
        scene = entry_scene(bases[entry.source].scene(), entry)
        if stored is None and options.backend == "numba":
            _set_threads(threads)
        tolerance = stored.tolerance if stored is not None else None  # None: crosscheck computes the bounds
        # the report's 'softraster explain SCENE' line can name the scene only where no orbit or
        # shading of the entry changes it (explain takes a size, not those)
        plain = not any(k.startswith(("phi", "theta", "radius", "shading")) for k in entry.parameters)
        result = crosscheck(scene, image, image_name, options.subpixel_bits, stored,
                            tolerance, scene_name=entry.scene if plain else "SCENE", backend=options.backend)
        return Checked(entry.id, result.counts, result.ok, result.loose_fraction(), result.summary(),
                       None if result.ok else result)
