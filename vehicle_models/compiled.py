"""The one place the project imports numba: compiled kernels, and plain Python without numba.

numba is a dependency; the fallback only keeps a broken install usable (the same code then runs as
slow Python, with the same numbers). Kernels are decorated with :func:`njit`, which takes numba's own
options, or with :func:`jit`, the options of the project's array kernels.

numba caches a compiled function keyed on its *own* source file only: a cached kernel that calls a
compiled helper defined in another module keeps running the helper's old code after that module
changes. :func:`jit`'s ``depends`` (and :func:`source_tag` for callers that build their names
themselves) name the kernel after a hash of those modules' sources, so that each version of them gets
its own cache entry.
"""

from __future__ import annotations

import hashlib
import sys
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

try:
    from numba import njit as numba_njit
except ImportError:  # pragma: no cover - numba is a dependency; this keeps a broken install usable
    numba_njit = None

__all__ = ["HAVE_NUMBA", "dependency_tag", "jit", "njit", "source_files", "source_tag"]

HAVE_NUMBA: bool = numba_njit is not None
"""Whether numba is installed (kernels are compiled); without it they run as plain Python."""


def njit(*args, depends: tuple[ModuleType, ...] = (), **kwargs):
    """``numba.njit`` with its options (``@njit`` or ``@njit(cache=True, ...)``); without numba a
    decorator that returns the function unchanged (both forms). ``depends``: modules whose compiled
    helpers the function calls; it is then named after their :func:`source_tag` (see :func:`jit`)."""

    def tagged(fn):
        if depends:
            tag = source_tag(*depends)
            fn.__name__ = f"{fn.__name__}_{tag}"
            fn.__qualname__ = f"{fn.__qualname__}_{tag}"
        return fn

    if args and callable(args[0]):
        fn = tagged(args[0])
        return numba_njit(fn, *args[1:], **kwargs) if numba_njit is not None else fn

    def wrap(fn):
        fn = tagged(fn)
        return numba_njit(*args, **kwargs)(fn) if numba_njit is not None else fn

    return wrap


def source_files(*modules: ModuleType) -> list[Path]:
    """The source files of ``modules``: a module's file, or every ``.py`` file of a package (sorted)."""
    files: list[Path] = []
    for module in modules:
        path = Path(module.__file__) if getattr(module, "__file__", None) else None
        if path is None:  # pragma: no cover - project modules always have a file
            continue
        if path.name == "__init__.py":
            files.extend(sorted(path.parent.rglob("*.py")))
        else:
            files.append(path)
    return files


def source_tag(*modules: ModuleType) -> str:
    """A 12-hex-digit hash of the sources of ``modules`` (see :func:`source_files`): a name suffix that
    changes whenever compiled code those modules hold changes."""
    h = hashlib.sha1()
    for path in source_files(*modules):
        try:
            h.update(path.read_bytes())
        except OSError:  # pragma: no cover - sources always ship with the package
            h.update(str(path).encode())
    return h.hexdigest()[:12]


def _module_of(kernel) -> str:
    return getattr(kernel, "py_func", kernel).__module__


def dependency_tag(*kernels) -> str:
    """12 hex digits hashing the source files of the modules that define ``kernels`` (the compiled
    functions a caller uses from other modules) and, transitively, of every module whose compiled
    functions those modules hold (a superset of what the kernels call: a spurious change only costs
    a recompilation, a missed one would serve stale code). The modules are found from the kernels
    themselves, so the tag follows a kernel that moves to another module; :func:`source_tag` is the
    same for callers that name the modules."""
    seen: list[str] = []
    todo = [_module_of(k) for k in kernels]
    while todo:
        name = todo.pop(0)
        if name in seen:
            continue
        seen.append(name)
        for value in vars(sys.modules[name]).values():
            inner = getattr(value, "py_func", None)  # a numba dispatcher
            if inner is not None and getattr(inner, "__module__", name) != name:
                todo.append(inner.__module__)
    h = hashlib.sha1()
    for name in sorted(seen):
        module = sys.modules[name]
        try:
            with open(module.__file__, "rb") as fh:
                h.update(fh.read())
        except (OSError, TypeError):  # pragma: no cover - sources always ship with the package
            h.update(module.__name__.encode())
    return h.hexdigest()[:12]


def jit(fn: Callable | None = None, *, depends: tuple[ModuleType, ...] = ()):
    """Compile ``fn`` as the project's array kernels are: ``njit(cache=True, nogil=True,
    error_model="numpy")``.

    NumPy's floating-point error model: a division by zero gives inf/NaN instead of raising, so the
    loops carry no zero checks (the same numbers otherwise; callers check the outputs).

    ``depends``: modules whose compiled helpers ``fn`` calls; the kernel is named after their
    :func:`source_tag` so that a change there does not leave a stale cached kernel. Usable as
    ``@jit``, ``@jit(depends=(mod,))`` or ``jit(fn)``.
    """

    def wrap(f):
        return njit(cache=True, nogil=True, error_model="numpy", depends=depends)(f)

    return wrap if fn is None else wrap(fn)
