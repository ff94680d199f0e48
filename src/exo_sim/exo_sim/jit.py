"""How the project compiles its physics and control laws: numba, with an on-disk cache keyed
by the sources of :data:`COMPILED_MODULES` (where it lives, and why: docs/ARCHITECTURE.md).

:func:`njit` is ``numba.njit`` with ``cache=True``; ``error_model="numpy"`` (a division by
zero gives inf/NaN, as plain floats do on a diverging state; callers test for finiteness);
no ``fastmath`` (IEEE arithmetic in the written order: compiled and plain Python give the same
floats). :func:`compile_plain` compiles the plain control laws of :mod:`exo_control` (which
needs no numba): one source for the plain-Python node and the compiled loop.
"""
from __future__ import annotations

import functools
import hashlib
import importlib.util
import os
import types

import numba

__all__ = ["njit", "compile_plain", "COMPILED_MODULES", "cache_dir"]

#: Modules with functions compiled through this module (the cache key covers their sources).
COMPILED_MODULES = ("exo_sim.jit", "exo_sim.physics", "exo_control.common", "exo_control.psmc",
                    "exo_control.pid", "exo_tools.trajectories", "exo_tools.closed_loop")


def cache_dir() -> str:
    """The numba cache directory of this process (docs/ARCHITECTURE.md)."""
    digest = hashlib.sha256(numba.__version__.encode())
    for name in COMPILED_MODULES:
        try:
            spec = importlib.util.find_spec(name)
        except ImportError:   # parent package not installed: not part of this process
            continue
        if spec is not None and spec.origin and os.path.isfile(spec.origin):
            with open(spec.origin, "rb") as f:
                digest.update(name.encode() + b"\0" + f.read())
    base = os.environ.get("EXO_NUMBA_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "exo", "numba")
    return os.path.join(base, digest.hexdigest()[:16])


numba.config.CACHE_DIR = cache_dir()


def njit(fn):
    """``numba.njit`` with the project's settings (module docstring)."""
    return numba.njit(cache=True, error_model="numpy")(fn)


@functools.cache
def compile_plain(fn):
    """``fn`` (a plain Python function of floats and tuples) compiled by :func:`njit`, with
    every plain function of the project's packages that it calls compiled the same way (the
    compiled copy sees compiled callees; ``fn`` itself stays plain Python; one per ``fn``)."""
    glb = dict(fn.__globals__)
    for name in fn.__code__.co_names:
        callee = glb.get(name)
        if isinstance(callee, types.FunctionType) and callee.__module__ in COMPILED_MODULES:
            glb[name] = compile_plain(callee)
    clone = types.FunctionType(fn.__code__, glb, fn.__name__, fn.__defaults__, fn.__closure__)
    clone.__module__, clone.__qualname__, clone.__doc__ = fn.__module__, fn.__qualname__, fn.__doc__
    return njit(clone)
