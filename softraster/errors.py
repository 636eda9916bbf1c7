"""softraster's error classes. Each is a ``ValueError``: bad input, named in the message."""


class SoftrasterError(ValueError):
    """Base class of every error softraster raises about its input."""


class SingularMatrixError(SoftrasterError):
    """A matrix that must be inverted is singular (or non-finite)."""


class MeshFormatError(SoftrasterError):
    """A mesh file is malformed; the message names the file, the section and the value."""


class ImageFormatError(SoftrasterError):
    """An image file cannot be compared: not readable, or not 8 bits per channel."""


class SceneError(SoftrasterError):
    """A scene (or scene file) is invalid; the message names the key (and line)."""


class PathError(SoftrasterError):
    """A path that cannot name a usable file: a NUL byte, a name too long for the file system,
    ``~user`` of an unknown user, or an input that is not a regular file (a FIFO, a device, a
    folder). A missing file stays ``FileNotFoundError``."""


class LimitError(SoftrasterError):
    """The input asks for more than a documented limit (``softraster.limits``): vertices,
    triangles, cylinder subdivisions, image pixels. Raised before anything is allocated."""


class GLUnavailableError(RuntimeError):
    """No OpenGL 4.3 context could be created; the message says what to install."""
