"""The exercise's figures 1-4 as named scenes (``docs/SCENES.md``, "The figures").

``figure_scene("fig2-top")`` builds one view; ``FIGURES`` lists them all and ``SHEETS`` how
the exercise lays each figure out (rows of views) for a contact sheet.

Meshes are drawn indexed by default (``mode="indexed"``); ``mode="soup"`` draws the triangle
soup the course loader makes. Both give the same image: indexing only saves vertex work.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from . import mesh as _mesh
from . import vmlib
from .assets import asset
from .scene import Draw, OrbitCamera, Scene

MODES = ("indexed", "soup")

#: figure name -> one-line description
FIGURES = {
    "fig1-top": "Figure 1: the cylinder's normals as colours, seen from the top (the top cap is green)",
    "fig2-default": "Figure 2: the lit cylinder, default view at start-up",
    "fig2-top": "Figure 2: the lit cylinder from the top (the top cap is lit)",
    "fig2-bottom": "Figure 2: the lit cylinder from the bottom (the bottom cap is dark)",
    "fig3-lit-front": "Figure 3: the lit Armadillo, front",
    "fig3-lit-three-quarter": "Figure 3: the lit Armadillo, three-quarter view",
    "fig3-lit-back": "Figure 3: the lit Armadillo, back",
    "fig3-normals-front": "Figure 3: the Armadillo's normals as colours, front",
    "fig3-normals-three-quarter": "Figure 3: the Armadillo's normals as colours, three-quarter view",
    "fig3-normals-back": "Figure 3: the Armadillo's normals as colours, back",
    "fig4-roll": "Figure 4: a roll of 400 lit Armadillos on a 20 x 20 grid (the performance scene)",
}

#: figure -> rows of view names, as the exercise's figure arranges them
SHEETS = {
    "fig1": [["fig1-top"]],
    "fig2": [["fig2-default", "fig2-top", "fig2-bottom"]],
    "fig3": [
        ["fig3-lit-front", "fig3-lit-three-quarter", "fig3-lit-back"],
        ["fig3-normals-front", "fig3-normals-three-quarter", "fig3-normals-back"],
    ],
    "fig4": [["fig4-roll"]],
}

ARMADILLO_VIEWS = {"front": (0.0, 0.2, 3.0), "three-quarter": (0.8, 0.2, 3.0), "back": (np.pi, 0.2, 3.0)}
ROLL_GRID, ROLL_SPACING = 20, 2.5


def figure_cylinder() -> _mesh.SimpleMeshData:
    """``make_cylinder(True, 128, (0.4, 0.4, 0.4), Rz(pi/2) @ S(8, 2, 2))``: 8 tall along +y."""
    return _mesh.make_cylinder(True, 128, (0.4, 0.4, 0.4), vmlib.make_rotation_z(np.pi / 2) @ vmlib.make_scaling(8, 2, 2))


@lru_cache(maxsize=2)
def armadillo(mode: str = "indexed") -> _mesh.SimpleMeshData:
    """``assets/Armadillo.comp3811bin``, indexed or as the course loader's soup (cached: meshes are immutable)."""
    from .formats.comp3811bin import load_comp3811bin

    return load_comp3811bin(asset("Armadillo.comp3811bin"), indexed=(mode == "indexed"))


def roll_transforms() -> list[np.ndarray]:
    """``model2world`` of the 400 Armadillos: a 20 x 20 grid in x and z, spacing 2.5, centred."""
    offsets = (np.arange(ROLL_GRID) - (ROLL_GRID - 1) / 2) * ROLL_SPACING
    return [vmlib.make_translation((x, 0.0, z)) for z in offsets for x in offsets]


def figure_scene(name: str, mode: str = "indexed", width: int = 1280, height: int = 720) -> Scene:
    """The named view as a ``Scene`` (the exercise's program setup, 1280 x 720 by default)."""
    if name not in FIGURES:
        raise ValueError(f"unknown figure scene {name!r}; known: {', '.join(FIGURES)}")
    if mode not in MODES:
        raise ValueError(f"unknown mode {mode!r}; choose {' or '.join(MODES)}")
    if name.startswith(("fig1", "fig2")):
        cyl = figure_cylinder() if mode == "soup" else _mesh.to_indexed(figure_cylinder())
        shading = "normals" if name.startswith("fig1") else "lit"
        camera = {"default": OrbitCamera(0.0, 0.0, 10.0), "top": OrbitCamera(0.0, np.pi / 3, 20.0),
                  "bottom": OrbitCamera(0.0, -np.pi / 3, 20.0)}[name.split("-", 1)[1]]
        draws = [Draw(cyl, shading=shading)]
    elif name.startswith("fig3"):
        _, shading, view = name.split("-", 2)
        camera = OrbitCamera(*ARMADILLO_VIEWS[view])
        draws = [Draw(armadillo(mode), shading=shading)]
    else:  # fig4-roll
        camera = OrbitCamera(0.0, 0.75, 60.0)
        mesh = armadillo(mode)
        draws = [Draw(mesh, m) for m in roll_transforms()]
    return Scene(draws, width=width, height=height, camera=camera)


def sized_figure(name: str, width: int | None = None, height: int | None = None, mode: str | None = None) -> Scene:
    """:func:`figure_scene` where what an option, a manifest key or an argument left out
    (``None``) keeps the figure's own: 1280 x 720, indexed. One resolver of a figure name
    for the CLI, the batch and ``assert_matches_reference``."""
    size = {k: v for k, v in (("width", width), ("height", height)) if v is not None}
    return figure_scene(name, mode=mode or "indexed", **size)
