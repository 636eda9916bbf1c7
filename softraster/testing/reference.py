"""``assert_matches_reference``: one line in a user's test suite to check a GPU's picture."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from ..crosscheck import CrosscheckResult, crosscheck, write_report
from ..scene import Scene


def assert_matches_reference(image, scene: Scene, subpixel_bits: int = 8, report_dir=None,
                             max_unexplained: int = 0) -> CrosscheckResult:
    """Fail unless ``image`` is a correct rendering of ``scene``.

    Parameters
    ----------
    image : (H, W, 3) uint8 array, or a path to a PNG / ``.npy``
        The picture under test, row 0 at the top (flip ``glReadPixels`` output first).
    scene : Scene
        What it should show; rendered by the reference.
    subpixel_bits : int
        Sub-pixel precision of the implementation under test (8 on most GPUs, 4 on some).
    report_dir : path, optional
        Where to write the HTML report when the check fails (default: a new temporary folder).
    max_unexplained : int
        Unexplained pixels to tolerate (0: every difference must be explainable).

    Returns the :class:`~softraster.crosscheck.CrosscheckResult` when it passes; raises
    ``AssertionError`` with the counts, the report's path and the likely mistakes
    (:mod:`softraster.diagnose`) when it does not.
    """
    if isinstance(image, (str, Path)):
        from ..compare import load_image

        name, image = str(image), load_image(image)
    else:
        name, image = "image", np.asarray(image)
    result = crosscheck(scene, image, other_name=name, subpixel_bits=subpixel_bits)
    if result.unexplained > max_unexplained:
        from ..diagnose import diagnose

        result.diagnosis = diagnose(scene, result)
        folder = Path(report_dir) if report_dir is not None else Path(tempfile.mkdtemp(prefix="softraster-crosscheck-"))
        index = write_report(result, folder, overwrite=True)
        lines = "".join(f"\n{line}" for line in result.diagnosis.lines())
        raise AssertionError(f"{result.summary()}\nreport: {index}{lines}")
    return result
