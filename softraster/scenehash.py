"""A scene's content hash: equal hashes mean the reference draws the same picture.

``scene_hash(scene) -> str`` (64 hex digits, SHA-256) covers everything the pipeline reads:
the size, every draw's mesh arrays (positions, colours, normals, indices: dtype, shape and
bytes), its ``model2world`` and shading, in order, the *effective* world-to-camera and
projection matrices (an orbit camera and the matrix it makes hash alike, as do the default
projection and the same matrix written out), the light, the clear colour and the GL state.
It does not depend on object identity, the process, the platform's byte order or Python's
hash seed, so a hash stored beside a reference image still means the same scene next year.
Stored references (:mod:`softraster.testing.baseline`) use it to tell when they are stale.
"""

from __future__ import annotations

import hashlib
import struct

import numpy as np

from .scene import Scene

#: Changes whenever the fields hashed, or their encoding, change (old hashes then mismatch).
HASH_FORMAT = b"softraster scene hash 1"


def _array(h, a) -> None:
    # little-endian so that the bytes, not just the values, are the same on every machine
    a = np.ascontiguousarray(a)
    a = a.astype(a.dtype.newbyteorder("<"), copy=False)
    h.update(f"{a.dtype.str}{a.shape}".encode())
    h.update(a.tobytes())


def mesh_digest(mesh) -> bytes:
    """SHA-256 of one mesh's arrays (32 bytes); ``indices`` ``None`` (a soup) hashes as such."""
    h = hashlib.sha256()
    for name in ("positions", "colors", "normals"):
        _array(h, getattr(mesh, name))
    if mesh.indices is None:
        h.update(b"soup")
    else:
        _array(h, mesh.indices)
    return h.digest()


def scene_hash(scene: Scene) -> str:
    """SHA-256 hex digest of what determines ``scene``'s picture (see the module docstring)."""
    if not isinstance(scene, Scene):
        raise TypeError(f"scene_hash: expected a Scene, got {type(scene).__name__}")
    h = hashlib.sha256(HASH_FORMAT)
    h.update(struct.pack("<II???", scene.width, scene.height, bool(scene.depth_test), bool(scene.cull_back_faces),
                         bool(scene.srgb)))
    for a in (scene.world2camera, scene.projection_matrix, scene.light.direction, scene.light.diffuse,
              scene.light.ambient, scene.clear_color):
        _array(h, a)
    h.update(struct.pack("<Q", len(scene.draws)))
    digests = {}  # the roll draws one mesh 400 times: hash its arrays once
    for d in scene.draws:
        key = id(d.mesh)
        if key not in digests:
            digests[key] = mesh_digest(d.mesh)
        h.update(digests[key])
        _array(h, d.model2world)
        h.update(d.shading.encode() + b"\0")
    return h.hexdigest()
