"""Getting a real OpenGL 4.3 context without a window, and saying why when there is none.

The GL backend (:mod:`softraster.backends.gl_backend`) and the tests' ``gl_ctx`` fixture get
their context here: a standalone moderngl context over EGL (``backend="egl"``; without it
moderngl looks for an X display). On a machine without a GPU this is Mesa's llvmpipe; on one
with a GPU, the vendor's driver through the glvnd EGL loader (``docs/GL-ORACLE.md``).

Nothing here is cached: every call makes a new context that the caller owns and releases
(no module-level GL state, ``DESIGN.md``).
"""

from __future__ import annotations

import ctypes
import glob
import os

from .errors import GLUnavailableError

#: The OpenGL version the seed's shaders need (``#version 430``, explicit uniform locations).
REQUIRED_GL = 430

#: ``(what to load, Debian package that provides it)``, in the order a context needs them.
_LIBRARIES = (
    ("libEGL.so.1", "libegl1"),
    ("libOpenGL.so.0", "libopengl0"),
    ("libGL.so.1", "libgl1"),
)
#: Mesa's software drivers: llvmpipe/softpipe live in ``swrast_dri.so`` (libgl1-mesa-dri).
_DRI_DRIVER = "swrast_dri.so"
_DRI_DIRS = ("/usr/lib/x86_64-linux-gnu/dri", "/usr/lib/aarch64-linux-gnu/dri", "/usr/lib64/dri", "/usr/lib/dri")

INSTALL_HINT = (
    "Install a headless OpenGL: on Debian/Ubuntu\n"
    "    apt-get install -y --no-install-recommends libegl1 libgl1-mesa-dri libopengl0 libgl1\n"
    "and the Python binding:\n"
    "    pip install 'softraster[gl]'    (or: pip install moderngl)"
)


def missing_gl_libraries() -> list[str]:
    """Which of the libraries a headless context needs cannot be found, as ``"lib (package)"``.

    Only a diagnosis for error messages: the loader is asked for each shared library, and the
    usual DRI directories (plus ``LIBGL_DRIVERS_PATH``) are searched for Mesa's software
    driver. A machine with a vendor driver but no Mesa may lack ``swrast_dri.so`` and still
    have a working context, so this is called only after creating one has failed.
    """
    missing = []
    for soname, package in _LIBRARIES:
        try:
            ctypes.CDLL(soname)
        except OSError:
            missing.append(f"{soname} ({package})")
    dirs = [d for d in os.environ.get("LIBGL_DRIVERS_PATH", "").split(os.pathsep) if d] + list(_DRI_DIRS)
    dirs += glob.glob("/usr/lib/*/dri")
    if not any(os.path.exists(os.path.join(d, _DRI_DRIVER)) for d in dirs):
        missing.append(f"{_DRI_DRIVER} (libgl1-mesa-dri)")
    return missing


def create_context(require: int = REQUIRED_GL):
    """A new standalone OpenGL context (moderngl, EGL), at least version ``require``.

    Returns
    -------
    moderngl.Context
        Owned by the caller, who must ``release()`` it. Use it inside ``with ctx:``: a
        standalone context is only current on the thread until another one is made current
        (and moderngl does not switch back by itself: after creating and releasing a second
        context, calls on the first one silently go nowhere).

    Raises
    ------
    GLUnavailableError
        moderngl is not installed, or no context of that version could be created; the
        message says what is missing and how to install it.
    """
    try:
        import moderngl
    except ImportError as exc:
        raise GLUnavailableError(
            f"the GL backend needs the Python package moderngl, which cannot be imported ({exc}).\n"
            f"{INSTALL_HINT}"
        ) from exc
    try:
        return moderngl.create_context(standalone=True, backend="egl", require=require)
    except Exception as exc:  # moderngl/glcontext raise bare Exception, ValueError, OSError...
        missing = missing_gl_libraries()
        found = ("missing: " + ", ".join(missing)) if missing else "all the usual libraries were found"
        raise GLUnavailableError(
            f"cannot create a headless OpenGL {require // 100}.{require % 100 // 10} context "
            f"(moderngl, EGL): {type(exc).__name__}: {exc}\n"
            f"Libraries {found}.\n{INSTALL_HINT}"
        ) from exc


# GL enums for the attachment query below (glext.h).
GL_FRAMEBUFFER = 0x8D40
GL_COLOR_ATTACHMENT0 = 0x8CE0
GL_DEPTH_ATTACHMENT = 0x8D00
GL_FRAMEBUFFER_ATTACHMENT_COLOR_ENCODING = 0x8210
GL_FRAMEBUFFER_ATTACHMENT_COMPONENT_TYPE = 0x8211
GL_FRAMEBUFFER_ATTACHMENT_RED_SIZE = 0x8212
GL_FRAMEBUFFER_ATTACHMENT_DEPTH_SIZE = 0x8216
GL_SRGB = 0x8C40
GL_LINEAR = 0x2601


def framebuffer_attachments(fbo) -> dict | None:
    """What the driver actually allocated for ``fbo``'s colour 0 and depth attachments.

    moderngl exposes no ``glGetFramebufferAttachmentParameteriv``, and it silently ignores
    ``internal_format`` for renderbuffers (a renderbuffer asked to be ``GL_SRGB8_ALPHA8``
    comes out linear ``RGBA8``), so the backend asks the driver itself, through the glvnd
    dispatch library, which forwards to the current context. Call it inside ``with ctx:``.

    Returns
    -------
    dict or None
        ``{"color_encoding": "srgb" | "linear", "color_red_bits": int, "depth_bits": int}``;
        ``None`` where the query cannot be reached (no glvnd ``libOpenGL``/``libGL``).
    """
    fn = None
    for soname in ("libOpenGL.so.0", "libGL.so.1"):
        try:
            fn = ctypes.CDLL(soname).glGetFramebufferAttachmentParameteriv
            break
        except (OSError, AttributeError):
            continue
    if fn is None:
        return None
    fn.argtypes = [ctypes.c_uint, ctypes.c_uint, ctypes.c_uint, ctypes.POINTER(ctypes.c_int)]
    fn.restype = None
    fbo.use()

    def query(attachment, pname):
        value = ctypes.c_int(-1)
        fn(GL_FRAMEBUFFER, attachment, pname, ctypes.byref(value))
        return value.value

    encoding = query(GL_COLOR_ATTACHMENT0, GL_FRAMEBUFFER_ATTACHMENT_COLOR_ENCODING)
    return {
        "color_encoding": {GL_SRGB: "srgb", GL_LINEAR: "linear"}.get(encoding, hex(encoding)),
        "color_red_bits": query(GL_COLOR_ATTACHMENT0, GL_FRAMEBUFFER_ATTACHMENT_RED_SIZE),
        "depth_bits": query(GL_DEPTH_ATTACHMENT, GL_FRAMEBUFFER_ATTACHMENT_DEPTH_SIZE),
    }
