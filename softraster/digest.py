"""Content hashes: ``scene_sha256(scene)`` changes exactly when what the scene renders may change.

The hash covers every field of the ``Scene`` (size, camera, projection, light, clear colour,
state) and of each ``Draw`` (the mesh's arrays with their dtypes and shapes, ``model2world``,
shading), in draw order. Two scenes built separately from the same file give the same
hash; editing a scene file or a mesh it loads changes it.
"""

from __future__ import annotations

import hashlib
import json

import numpy as np

from .mesh import SimpleMeshData
from .scene import OrbitCamera, Scene


def _array(h, a) -> None:
    a = np.ascontiguousarray(a)
    h.update(f"{a.dtype.str}{a.shape};".encode())
    h.update(a.tobytes())


def mesh_sha256(mesh: SimpleMeshData) -> str:
    """Hex sha256 of a mesh's positions, colours, normals and indices (None hashes as such)."""
    h = hashlib.sha256(b"softraster mesh 1;")
    for name in ("positions", "colors", "normals", "indices"):
        a = getattr(mesh, name)
        h.update(name.encode())
        if a is None:
            h.update(b"None;")
        else:
            _array(h, a)
    return h.hexdigest()


def scene_sha256(scene: Scene, memo: dict | None = None) -> str:
    """Hex sha256 of everything ``scene`` renders from.

    ``memo`` (a dict the caller keeps) remembers mesh hashes by object identity, so that
    many scenes sharing one large mesh hash it once; keep the meshes alive while it is used.
    """
    memo = {} if memo is None else memo
    h = hashlib.sha256(b"softraster scene 1;")
    camera = scene.camera
    if isinstance(camera, OrbitCamera):
        h.update(json.dumps(["orbit", float(camera.phi), float(camera.theta), float(camera.radius)]).encode())
    else:
        _array(h, camera)
    h.update(json.dumps([int(scene.width), int(scene.height), bool(scene.depth_test), bool(scene.cull_back_faces),
                         bool(scene.srgb)]).encode())
    for a in (scene.projection_matrix, scene.light.direction, scene.light.diffuse, scene.light.ambient, scene.clear_color):
        _array(h, a)
    for draw in scene.draws:
        key = id(draw.mesh)
        if key not in memo:
            memo[key] = (draw.mesh, mesh_sha256(draw.mesh))  # the mesh is kept so its id stays unique
        h.update(memo[key][1].encode())
        _array(h, draw.model2world)
        h.update(draw.shading.encode())
        # the fragment-shader variants and the uploaded normal matrix (diagnose's mistakes) draw other pictures
        h.update(json.dumps([bool(draw.renormalize), None if draw.output_gamma is None else float(draw.output_gamma)]).encode())
        if draw.normal_matrix_override is None:
            h.update(b"normal matrix: inverse transpose;")
        else:
            _array(h, draw.normal_matrix_override)
    return h.hexdigest()
