"""softraster: the OpenGL pipeline of exercise G.5, on the CPU, as ground truth."""

from . import vmlib
from .errors import GLUnavailableError, MeshFormatError, SceneError, SingularMatrixError, SoftrasterError
from .mesh import SimpleMeshData, concatenate, make_cylinder, to_indexed, to_soup

__version__ = "0.1.0"
