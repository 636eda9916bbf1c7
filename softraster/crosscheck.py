"""Cross-checking another implementation's image against the reference, pixel by pixel.

Every pixel where the other image differs from the reference is sorted into

* ``rounding``  -- off by at most one code: shader arithmetic, float-to-8-bit, sRGB encoders;
* ``edge``      -- within the bounds of a pixel whose centre lies within a sub-pixel step of
                   an edge (snapping precision may flip it);
* ``depth``     -- within the bounds of a pixel where surfaces lie within the depth
                   resolution of each other;
* ``interpolation`` -- within the bounds of a pixel whose colour changes when the
                   attributes are set up on slightly different (unsnapped) corners;
* ``unexplained`` -- outside every admissible value: a real error.

(``equal`` pixels need no explanation.) The bounds come from :mod:`softraster.tolerance`.
"""

from __future__ import annotations

import html
import json
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from .compare import max_channel_diff
from .frame import Frame
from .scene import Scene
from .tolerance import DEPTH, EDGE, INTERP, Tolerance

CLASSES = ("equal", "rounding", "edge", "depth", "interpolation", "unexplained")
EQUAL, ROUNDING, EDGE_CLASS, DEPTH_CLASS, INTERP_CLASS, UNEXPLAINED = range(len(CLASSES))
#: class -> colour in the class map (equal pixels show the reference, darkened)
CLASS_COLOURS = np.array([[0, 0, 0], [40, 90, 220], [255, 200, 0], [0, 220, 220], [190, 80, 255], [255, 0, 40]], dtype=np.uint8)


@dataclass
class CrosscheckResult:
    """The verdict on one image.

    reference : Frame -- the reference render (or a stored one: ``color``, ``covered``, ``renderer``)
    other : (H, W, 3) uint8 -- the image under test
    tolerance : Tolerance
    classes : (H, W) uint8 -- index into :data:`CLASSES` for every pixel
    other_name : str -- where the other image came from (renderer string or file)
    scene, scene_name : the scene checked and what the CLI calls it, for the report's pixel
        histories (none without the scene)
    diagnosis : softraster.diagnose.Diagnosis or None -- the likely mistakes, once diagnosed
    """

    reference: Frame
    other: np.ndarray
    tolerance: Tolerance
    classes: np.ndarray
    other_name: str
    scene: Scene | None = None
    scene_name: str = "SCENE"
    diagnosis: object = None

    @cached_property  # read by unexplained, ok, summary and to_dict: count once
    def counts(self) -> dict:
        """Pixels per class, e.g. ``{"equal": 921000, "rounding": 500, ..., "unexplained": 0}``."""
        c = np.bincount(self.classes.ravel(), minlength=len(CLASSES))
        return {name: int(c[i]) for i, name in enumerate(CLASSES)}

    @property
    def unexplained(self) -> int:
        return self.counts["unexplained"]

    @property
    def ok(self) -> bool:
        return self.unexplained == 0

    def loose_fraction(self) -> float:
        """Share of covered reference pixels that admit more than +-1 (tightness of the model)."""
        covered = self.reference.covered
        return float(self.tolerance.loose()[covered].sum() / max(int(covered.sum()), 1))

    def summary(self) -> str:
        counts = self.counts
        differing = sum(v for k, v in counts.items() if k != "equal")
        parts = ", ".join(f"{k} {v:,}" for k, v in counts.items() if k != "equal")
        verdict = "OK" if self.ok else "FAIL"
        return (
            f"{verdict}: {differing:,} of {self.classes.size:,} pixels differ ({parts}); "
            f"{100 * self.loose_fraction():.3f} % of covered pixels admit more than +-1 "
            f"(sub-pixel bits {self.tolerance.subpixel_bits})"
        )

    def to_dict(self) -> dict:
        ys, xs = np.nonzero(self.classes == UNEXPLAINED)
        return {
            "reference": self.reference.renderer,
            "other": self.other_name,
            "width": int(self.classes.shape[1]),
            "height": int(self.classes.shape[0]),
            "subpixel_bits": self.tolerance.subpixel_bits,
            "counts": self.counts,
            "loose_fraction": self.loose_fraction(),
            "ok": self.ok,
            "unexplained_pixels": [
                {"x": int(x), "y": int(y), "reference": self.reference.color[y, x].tolist(),
                 "other": self.other[y, x].tolist(), "lower": self.tolerance.lower[y, x].tolist(),
                 "upper": self.tolerance.upper[y, x].tolist()}
                for y, x in list(zip(ys, xs))[:100]
            ],
            "diagnosis": None if self.diagnosis is None else self.diagnosis.to_dict(),
        }


def classify(reference: np.ndarray, other: np.ndarray, tolerance: Tolerance) -> np.ndarray:
    """``(H, W) uint8`` class of every pixel of ``other`` (``(H, W, 3) uint8`` both)."""
    if reference.shape != other.shape:
        raise ValueError(
            f"images differ in size: reference is {reference.shape[1]}x{reference.shape[0]}, "
            f"other is {other.shape[1]}x{other.shape[0]} (width x height)"
        )
    diff = max_channel_diff(reference, other)
    admitted = tolerance.admits(other)
    classes = np.full(diff.shape, UNEXPLAINED, dtype=np.uint8)
    classes[admitted & (tolerance.reason & INTERP).astype(bool)] = INTERP_CLASS
    classes[admitted & (tolerance.reason & DEPTH).astype(bool)] = DEPTH_CLASS
    classes[admitted & (tolerance.reason & EDGE).astype(bool)] = EDGE_CLASS
    classes[admitted & (diff <= 1)] = ROUNDING
    classes[diff == 0] = EQUAL
    return classes


def crosscheck(scene: Scene, other: np.ndarray, other_name: str = "image", subpixel_bits: int = 8,
               reference: Frame | None = None, tolerance: Tolerance | None = None,
               scene_name: str = "SCENE", backend: str = "numba") -> CrosscheckResult:
    """Sort every pixel of ``other`` ((H, W, 3) uint8, row 0 at the top) against ``scene``'s reference
    (``scene_name``: how ``softraster explain`` names the scene, for the report).

    ``reference`` and ``tolerance``, when given (a stored reference), are used instead of
    rendering them; ``reference`` needs only ``color``, ``covered`` and ``renderer``.
    ``backend`` renders the reference and computes the bounds: ``"numba"`` (the same bits
    as the definition, compiled) or ``"numpy"`` (the definition).
    """
    from .diagnose import size_mismatch
    from .render import REFERENCE_BACKENDS, bounds, render

    if backend not in REFERENCE_BACKENDS:
        raise ValueError(f"crosscheck: backend must be one of {', '.join(REFERENCE_BACKENDS)}, got {backend!r}")

    other = np.asarray(other)
    if other.dtype != np.uint8 or other.ndim != 3 or other.shape[2] != 3:
        raise ValueError(f"crosscheck: expected an (H, W, 3) uint8 image, got {other.dtype} {other.shape}")
    mismatch = size_mismatch(scene, other.shape, how="scene.replace(width={w}, height={h})")
    if mismatch:  # said before rendering anything
        raise ValueError(f"crosscheck: {mismatch}")
    if reference is None:
        reference = render(scene, backend)
    if tolerance is None:
        tolerance = bounds(scene, backend, subpixel_bits)
    return CrosscheckResult(reference, other, tolerance, classify(reference.color, other, tolerance), other_name,
                            scene, scene_name)


def class_map(result: CrosscheckResult) -> np.ndarray:
    """``(H, W, 3) uint8`` picture of the classes: equal pixels show the reference dimmed."""
    img = CLASS_COLOURS[result.classes]
    equal = result.classes == EQUAL
    img[equal] = (result.reference.color[equal] // 4).astype(np.uint8)
    return img


def write_report(result: CrosscheckResult, folder, overwrite: bool = False) -> Path:
    """Write an HTML report (``index.html`` + PNGs + ``report.json``) into ``folder``; return its path."""
    from .compare import diff_heatmap
    from .fileio import write_bytes_atomic
    from .history_html import history_section
    from .images import save_png

    folder = Path(folder)
    index = folder / "index.html"
    if index.exists() and not overwrite:
        raise FileExistsError(f"{index} exists; pass overwrite=True to replace the report")
    folder.mkdir(parents=True, exist_ok=True)
    pictures = {
        "reference.png": result.reference.color,
        "other.png": result.other,
        "difference.png": diff_heatmap(result.reference.color, result.other),
        "classes.png": class_map(result),
    }
    for name, img in pictures.items():
        save_png(folder / name, img, overwrite=True)
    report = result.to_dict()
    write_bytes_atomic(folder / "report.json", json.dumps(report, indent=2).encode())
    rows = "".join(
        f"<tr><td><span class=sw style='background:rgb{tuple(int(v) for v in CLASS_COLOURS[i])}'></span>"
        f"{name}</td><td>{report['counts'][name]:,}</td></tr>"
        for i, name in enumerate(CLASSES)
    )
    bad = "".join(
        f"<tr><td>{p['x']}</td><td>{p['y']}</td><td>{p['reference']}</td><td>{p['other']}</td>"
        f"<td>{p['lower']} .. {p['upper']}</td></tr>"
        for p in report["unexplained_pixels"]
    )
    figures = "".join(
        f"<figure><a href='{n}'><img src='{n}'></a><figcaption>{c}</figcaption></figure>"
        for n, c in [("reference.png", f"reference ({html.escape(report['reference'])})"),
                     ("other.png", f"other ({html.escape(report['other'])})"),
                     ("difference.png", "difference (max channel, log scale)"),
                     ("classes.png", "classes")]
    )
    page = f"""<!doctype html><html><head><meta charset=utf-8><title>softraster crosscheck</title>
<style>body{{font-family:sans-serif;margin:2em;background:#fafafa}} figure{{display:inline-block;margin:.5em}}
img{{max-width:46vw;image-rendering:pixelated;border:1px solid #ccc}} .sw{{display:inline-block;width:1em;height:1em;
margin-right:.4em;vertical-align:middle;border:1px solid #888}} td{{padding:.2em .8em}} .ok{{color:#080}} .fail{{color:#c00}}</style>
</head><body><h1>softraster crosscheck: <span class={'ok' if result.ok else 'fail'}>{'OK' if result.ok else 'FAIL'}</span></h1>
<p>{html.escape(result.summary())}</p>{'' if result.diagnosis is None else result.diagnosis.html()}<table>{rows}</table>{figures}
{history_section(result)}
{'<h2>First unexplained pixels</h2><table><tr><th>x</th><th>y</th><th>reference</th><th>other</th><th>admissible</th></tr>' + bad + '</table>' if bad else ''}
<p>Classes: <b>rounding</b> = off by one code; <b>edge</b> = the pixel centre lies within a sub-pixel step of an edge;
<b>depth</b> = surfaces within the depth buffer's resolution; <b>interpolation</b> = attributes set up on slightly different corners; <b>unexplained</b> = no correct implementation produces it.</p>
</body></html>"""
    write_bytes_atomic(index, page.encode())
    return index

