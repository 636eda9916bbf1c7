"""Numba's disk cache, keyed on everything a kernel is compiled from.

Numba keys a cached kernel (``cache=True``) on the content of the kernel's own module file
and on its bytecode. But a kernel is compiled from more than that: the helpers it calls or
inlines (``inline="always"``) and the global values it reads, frozen into the machine code
(Numba treats globals as constants), and those may live in other modules:
:mod:`~softraster.backends.numba_bounds_shade` inlines ``numba_kernels.fragment_colour``,
every kernel reads ``pipeline.setup.ONE``. An edit there leaves the kernel's cache entry
looking fresh, and the next run would load machine code compiled from the old helper or the
old constant: wrong bits, silently.

:func:`key_on_dependencies` gives the cached kernels of a module a cache whose index is
stamped with the module file (as Numba's) *and* with :func:`dependency_digest` of the
kernel: a hash of the code of every jitted function it reaches (its own, its callees', theirs,
in any module), their compile options, and every global value they read. When any of those
changes, Numba finds the index stale, as it does when the kernel's own file changes, and
compiles the kernel again (once; the new entry replaces the old). Comments, docstrings of
other functions and line numbers do not enter the digest.

This reaches into ``numba.core.caching`` (its ``FunctionCache`` and index file, public in
all but name since Numba 0.4x); ``tests/test_numba_cache.py`` checks that an edit of a helper
module recompiles a kernel of another module that inlines it.
"""

from __future__ import annotations

import hashlib
import types

import numpy as np
from numba.core.caching import FunctionCache, IndexDataCacheFile
from numba.core.dispatcher import Dispatcher
from numba.core.extending import _Intrinsic

#: global values whose ``repr`` is exact and the same in every process (no memory addresses,
#: no set order)
_PLAIN = (bool, int, float, complex, str, bytes, type(None), np.generic, np.dtype)
#: packages whose code is followed no further than its names (Numba's cache index is stamped
#: with Numba's version already)
_LIBRARIES = ("numba", "llvmlite", "numpy", "builtins")


def dependency_digest(kernel) -> str:
    """Hex digest of what ``kernel`` (a Numba dispatcher, or a plain function) is compiled
    from: the code (bytecode, constants, names; not line numbers) and compile options of every
    jitted function it reaches through its globals, and the values of the globals they read
    (plain values, tuples of them and arrays exactly; other objects by type); and the code of
    a compiler given as an option (``pipeline_class``: its passes shape the machine code)."""
    h = hashlib.sha256()
    _feed_function(kernel, h, set())
    return h.hexdigest()


def _feed_function(fn, h, seen: set) -> None:
    options = {}
    if isinstance(fn, Dispatcher):  # (Numba keeps the compiler given as pipeline_class apart)
        options, fn = dict(fn.targetoptions, pipeline_class=fn._compiler.pipeline_class), fn.py_func
    if id(fn) in seen:
        return
    seen.add(id(fn))
    h.update(f"{fn.__module__}.{fn.__qualname__} {sorted(options.items())!r}\n".encode())
    if _is_library(fn.__module__):
        return
    for value in options.values():
        if isinstance(value, type):  # (the compiler: the code of its passes)
            _feed_value(value, h, seen)
    names = _feed_code(fn.__code__, h)
    for value in (fn.__defaults__ or ()) + tuple(c.cell_contents for c in fn.__closure__ or ()):
        _feed_value(value, h, seen)
    for name in sorted(names):
        if name in fn.__globals__:
            h.update(f"{name}=".encode())
            _feed_value(fn.__globals__[name], h, seen)
            if isinstance(fn.__globals__[name], types.ModuleType):
                _feed_module_attributes(fn.__globals__[name], names, h, seen)


def _feed_module_attributes(module: types.ModuleType, names: set, h, seen: set) -> None:
    """Feed the attributes of ``module`` that the code may read as ``module.name`` (``names``
    holds attribute names too): the jitted functions and the values Numba freezes (a kernel
    that calls ``K.helper`` through a module global is compiled from ``helper``'s code)."""
    for name in sorted(names):
        value = getattr(module, name, None)
        if isinstance(value, (Dispatcher, np.ndarray, tuple) + _PLAIN) and value is not None:
            h.update(f"{module.__name__}.{name}=".encode())
            _feed_value(value, h, seen)


def _feed_class(cls: type, h, seen: set) -> None:
    """Feed ``cls`` by name and, unless it is a library's, the code of its methods (and what
    they read)."""
    h.update(f"class:{cls.__module__}.{cls.__qualname__}\n".encode())
    if id(cls) in seen or _is_library(cls.__module__):
        return
    seen.add(id(cls))
    for base in cls.__mro__[1:]:  # (a base of the project's own: its methods shape the class's)
        if not _is_library(base.__module__):
            _feed_class(base, h, seen)
    for _, attr in sorted(vars(cls).items()):
        attr = attr.__func__ if isinstance(attr, (staticmethod, classmethod)) else attr
        if isinstance(attr, types.FunctionType):
            _feed_function(attr, h, seen)


def _is_library(module_name) -> bool:
    """Whether code of ``module_name`` is a library's (:data:`_LIBRARIES`: not followed)."""
    return (module_name or "").partition(".")[0] in _LIBRARIES


def _feed_code(code: types.CodeType, h) -> set:
    """Feed ``code`` (and the code nested in it: comprehensions, closures) to ``h``; return
    the global (and attribute) names it reads."""
    h.update(code.co_code)
    h.update(repr((code.co_names, code.co_varnames, code.co_freevars)).encode())
    names = set(code.co_names)
    for const in code.co_consts:
        if isinstance(const, types.CodeType):
            names |= _feed_code(const, h)
        else:  # (a frozenset's order may change from one process to the next)
            h.update(repr(sorted(map(repr, const)) if isinstance(const, frozenset) else const).encode())
    return names


def _feed_value(value, h, seen: set) -> None:
    if isinstance(value, (Dispatcher, types.FunctionType)):
        _feed_function(value, h, seen)
    elif isinstance(value, _PLAIN):
        h.update(f"{type(value).__name__}:{value!r}\n".encode())
    elif isinstance(value, tuple):
        h.update(b"(")
        for item in value:
            _feed_value(item, h, seen)
        h.update(b")")
    elif isinstance(value, np.ndarray):
        h.update(f"ndarray:{value.dtype.str}{value.shape}".encode())
        h.update(np.ascontiguousarray(value).tobytes())
    elif isinstance(value, types.ModuleType):
        h.update(f"module:{value.__name__}\n".encode())
    elif isinstance(value, type):
        _feed_class(value, h, seen)
    elif isinstance(value, _Intrinsic):  # (its typing function, and the code generator in it)
        _feed_function(value._defn, h, seen)
    else:  # (a Numba type, another object...: its type's name; Numba cannot freeze its state)
        h.update(f"{type(value).__module__}.{type(value).__qualname__}\n".encode())


class _DependencyKeyedCache(FunctionCache):
    """Numba's cache of one kernel, its index stamped with the kernel's module file (Numba's
    stamp) and with its :func:`dependency_digest`."""

    def __init__(self, kernel: Dispatcher):
        super().__init__(kernel.py_func)
        stamp = (self._impl.locator.get_source_stamp(), dependency_digest(kernel))
        self._cache_file = IndexDataCacheFile(self._cache_path, self._impl.filename_base, stamp)


def key_on_dependencies(namespace: dict) -> None:
    """Give every cached kernel defined in the module of ``namespace`` (its ``globals()``, at
    its end, before any kernel is compiled or loaded) a cache stamped with its
    :func:`dependency_digest`."""
    for value in list(namespace.values()):
        if (isinstance(value, Dispatcher) and value.py_func.__module__ == namespace["__name__"]
                and isinstance(value._cache, FunctionCache)):
            value._cache = _DependencyKeyedCache(value)
