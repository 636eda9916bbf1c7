"""A ``Scene`` written back as a TOML scene file, the inverse of :mod:`softraster.scenefile`.

``scene_to_toml(scene, meshes)`` gives text that ``load_scene_file`` reads back into the same
scene, bit for bit; it checks that itself and raises ``ValueError`` where it cannot. Meshes
are not written out vertex by vertex: ``meshes`` maps each mesh object of the scene to its
``[[mesh]]`` source (``{"asset": ...}``, ``{"path": ...}`` or ``{"cylinder": {...}}``).
Runs of draws of one mesh and shading translated on a regular lattice are written as one
``[[draw]]`` with a ``grid`` (figure 4's 400 Armadillos are four lines).
"""

from __future__ import annotations

import numpy as np

from .scene import DirectionalLight, OrbitCamera, Scene


def _num(v) -> str:
    """A float32 (or Python) number in the shortest form that reads back to the same value."""
    if isinstance(v, (np.floating,)):
        text = np.format_float_positional(v, unique=True, trim="0")
    else:
        text = repr(float(v))
    return text if any(c in text for c in ".e") or text in ("inf", "-inf") else text + ".0"


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    return _num(v)


def _degrees_comment(radians: float) -> str:
    return f"    # radians ({np.degrees(radians):.6g} degrees)"


def _grid(matrices) -> dict | None:
    """``{count, spacing}`` of a scenefile ``grid`` whose expansion is ``matrices``, or None."""
    m = np.asarray(matrices)
    if len(m) < 2 or not np.all(m[:, :, :3] == np.eye(4, 3, dtype=m.dtype)):
        return None  # not pure translations
    t = m[:, :3, 3].astype(np.float64)
    count, spacing = [], []
    for axis in range(3):
        values = np.unique(t[:, axis])
        count.append(len(values))
        spacing.append(float((values[-1] - values[0]) / (len(values) - 1)) if len(values) > 1 else 0.0)
    if int(np.prod(count)) != len(m) or not np.allclose(t.mean(axis=0), 0.0):
        return None
    return {"count": count, "spacing": spacing}


def _draw_tables(scene: Scene, names: dict) -> list[str]:
    out, draws, k = [], scene.draws, 0
    while k < len(draws):
        d = draws[k]
        end = k + 1
        while end < len(draws) and draws[end].mesh is d.mesh and draws[end].shading == d.shading:
            end += 1
        grid = _grid([x.model2world for x in draws[k:end]])
        if grid is None:
            end = k + 1
        lines = ["[[draw]]", f"mesh = {_value(names[id(d.mesh)])}", f"shading = {_value(d.shading)}"]
        if grid is not None:
            lines.append(f"grid = {_value(grid)}")
        elif not np.array_equal(d.model2world, np.eye(4, dtype=np.float32)):
            lines.append("transform = [" + ", ".join(_value(row) for row in d.model2world) + "]")
        out.append("\n".join(lines))
        k = end
    return out


def scene_to_toml(scene: Scene, meshes: dict, comment: str = "") -> str:
    """The scene file of ``scene``; ``meshes`` is ``{id(mesh): (name, source table)}``.

    Raises ``ValueError`` if a draw's mesh has no entry, or if the text would not read back
    to the same scene (then it is not printed as if it did).
    """
    for d in scene.draws:
        if id(d.mesh) not in meshes:
            raise ValueError("scene_to_toml: a draw's mesh has no [[mesh]] source (asset, path or cylinder)")
    parts = ["\n".join(f"# {line}".rstrip() for line in comment.splitlines())] if comment else []
    parts.append("\n".join([
        "[scene]", f"width = {scene.width}", f"height = {scene.height}",
        f"clear_color = {_value(scene.clear_color)}", f"depth_test = {_value(bool(scene.depth_test))}",
        f"cull_back_faces = {_value(bool(scene.cull_back_faces))}", f"srgb = {_value(bool(scene.srgb))}"]))
    if isinstance(scene.camera, OrbitCamera):
        c = scene.camera
        parts.append("\n".join(["[camera]                  # world2camera = T(0, 0, -radius) @ Rx(theta) @ Ry(phi)",
                                f"phi = {_num(c.phi)}" + _degrees_comment(c.phi),
                                f"theta = {_num(c.theta)}" + _degrees_comment(c.theta),
                                f"radius = {_num(c.radius)}"]))
    else:
        parts.append("[camera]\nmatrix = [" + ", ".join(_value(r) for r in scene.camera) + "]")
    if scene.projection is None:
        parts.append("[projection]              # make_perspective_projection(radians(fov), width/height, near, far)\n"
                     "fov_y_degrees = 60.0\nnear = 0.1\nfar = 100.0")
    else:
        parts.append("[projection]\nmatrix = [" + ", ".join(_value(r) for r in scene.projection) + "]")
    light, default = scene.light, DirectionalLight()
    direction = light.direction
    if np.array_equal(direction, default.direction):  # the seed's literal, not its normalised bits
        direction = DirectionalLight.__dataclass_fields__["direction"].default
    parts.append("\n".join(["[light]                   # world space, towards the light (normalised on loading)",
                            f"direction = {_value(direction)}", f"diffuse = {_value(light.diffuse)}",
                            f"ambient = {_value(light.ambient)}"]))
    names = {}
    for d in scene.draws:
        if id(d.mesh) not in names:
            name, source = meshes[id(d.mesh)]
            names[id(d.mesh)] = name
            parts.append("\n".join(["[[mesh]]", f"name = {_value(name)}"] + [f"{k} = {_value(v)}" for k, v in source.items()]
                                   + [f"indexed = {_value(d.mesh.is_indexed)}"]))
    parts += _draw_tables(scene, names)
    text = "\n\n".join(parts) + "\n"
    _check_round_trip(scene, text)
    return text


def _check_round_trip(scene: Scene, text: str) -> None:
    from .scenefile import parse_scene

    back = parse_scene(text, ".", "<written scene>")
    same = (back.width, back.height, back.depth_test, back.cull_back_faces, back.srgb) == (
        scene.width, scene.height, scene.depth_test, scene.cull_back_faces, scene.srgb)
    arrays = [(back.world2camera, scene.world2camera), (back.projection_matrix, scene.projection_matrix),
              (back.clear_color, scene.clear_color), (back.light.direction, scene.light.direction),
              (back.light.diffuse, scene.light.diffuse), (back.light.ambient, scene.light.ambient)]
    same = same and len(back.draws) == len(scene.draws) and all(np.array_equal(a, b) for a, b in arrays)
    checked = set()
    for a, b in zip(back.draws, scene.draws) if same else ():
        if a.shading != b.shading or not np.array_equal(a.model2world, b.model2world):
            same = False
            break
        if (id(a.mesh), id(b.mesh)) not in checked:
            checked.add((id(a.mesh), id(b.mesh)))
            for field in ("positions", "colors", "normals", "indices"):
                x, y = getattr(a.mesh, field), getattr(b.mesh, field)
                if (x is None) != (y is None) or (x is not None and not np.array_equal(x, y)):
                    same = False
    if not same:
        raise ValueError("scene_to_toml: the scene file would not read back to the same scene")
