"""Names for compiled kernels that stay correct under numba's on-disk cache.

numba caches a compiled function keyed on its *own* source file only: after a change to a kernel it
calls in another module (the rollout or lane-change kernels of :mod:`vehicle_models.maneuvers`, the
reward kernel), a cached caller would keep running the old code. Naming the caller after a hash of
those modules' sources gives each version of them its own cache entry.
"""

from __future__ import annotations

import hashlib
import sys

__all__ = ["dependency_tag"]


def _module_of(kernel) -> str:
    return getattr(kernel, "py_func", kernel).__module__


def dependency_tag(*kernels) -> str:
    """12 hex digits hashing the source files of the modules that define ``kernels`` (the compiled
    functions a caller uses from other modules) and, transitively, of every module whose compiled
    functions those modules hold (a superset of what the kernels call: a spurious change only costs
    a recompilation, a missed one would serve stale code). The modules are found from the kernels
    themselves, so the tag follows a kernel that moves to another module."""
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
