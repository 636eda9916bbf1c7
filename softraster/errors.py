"""softraster's error classes. Each is a ``ValueError``: bad input, named in the message."""


class SoftrasterError(ValueError):
    """Base class of every error softraster raises about its input."""


class SingularMatrixError(SoftrasterError):
    """A matrix that must be inverted is singular (or non-finite)."""


class MeshFormatError(SoftrasterError):
    """A mesh file is malformed; the message names the file, the section and the value."""


class SceneError(SoftrasterError):
    """A scene (or scene file) is invalid; the message names the key (and line)."""


class GLUnavailableError(RuntimeError):
    """No OpenGL 4.3 context could be created; the message says what to install."""
