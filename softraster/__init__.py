"""softraster: the OpenGL pipeline of exercise G.5, on the CPU, as ground truth.

>>> import softraster as sr
>>> cyl = sr.make_cylinder(True, 128, (0.4, 0.4, 0.4))
>>> frame = sr.render(sr.Scene([sr.Draw(cyl)]))
>>> frame.color.shape
(720, 1280, 3)
"""

from . import vmlib
from .errors import GLUnavailableError, MeshFormatError, SceneError, SingularMatrixError, SoftrasterError
from .explain import explain
from .frame import Frame
from .mesh import SimpleMeshData, concatenate, make_cylinder, to_indexed, to_soup
from .render import render
from .scene import Draw, DirectionalLight, OrbitCamera, Scene

__version__ = "0.1.0"

__all__ = [
    "Draw", "DirectionalLight", "Frame", "GLUnavailableError", "MeshFormatError", "OrbitCamera", "Scene",
    "SceneError", "SimpleMeshData", "SingularMatrixError", "SoftrasterError", "concatenate", "explain", "make_cylinder",
    "render", "to_indexed", "to_soup", "vmlib",
]
