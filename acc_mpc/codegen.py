"""CasADi functions compiled to C once and cached: the MPC's per-cycle stage evaluation.

The SQP evaluates its stage function (cost, rows, Jacobians and weights of the N stages: 309 × 20
outputs) two or three times per control cycle. CasADi's virtual machine takes over a hundred µs
per evaluation, the same function as C code a few (``levelk-acc bench mpc`` prints both, under
``stage_function``). :func:`compiled` generates that code
(``casadi.CodeGenerator``), compiles it with the system C compiler (``$CC``, else ``cc``) into
a shared library in a cache folder, loads it (``casadi.external``) and returns it in place of the
original — the first time a compiler run (about a second), later a file lookup.

The numbers do not change: the code is compiled without floating-point contraction or fast-math
(``-O2 -ffp-contract=off``), so every operation rounds as in the virtual machine, and each loaded
library is checked against the virtual machine on random inputs before it is used (bit for bit;
any difference and the original function is used, with a warning). Without a C compiler, or if
anything fails, the original function is returned (a warning says why, once per process): slower,
never wrong.

Cache folder: ``$LEVELK_ACC_CACHE/casadi``, else ``~/.cache/levelk-acc/casadi``; a library's name is
the SHA-256 of its C source, the compiler and the flags. ``LEVELK_ACC_CODEGEN=0`` turns compilation
off (the virtual machine everywhere).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import warnings
from pathlib import Path

import casadi as ca
import numpy as np

__all__ = ["CFLAGS", "bind_buffer", "cache_folder", "compiled"]

CFLAGS = ("-O2", "-fPIC", "-shared", "-ffp-contract=off", "-fno-fast-math")
_warned: set[str] = set()


def cache_folder() -> Path:
    """Where compiled functions are kept (``$LEVELK_ACC_CACHE/casadi``, else under ``~/.cache``)."""
    env = os.environ.get("LEVELK_ACC_CACHE")
    return (Path(env) if env else Path.home() / ".cache" / "levelk-acc") / "casadi"


def _warn(reason: str) -> None:
    if reason not in _warned:
        _warned.add(reason)
        warnings.warn(
            f"CasADi stage function not compiled ({reason}); acc_mpc uses CasADi's virtual "
            "machine (the same numbers, slower)",
            RuntimeWarning,
            stacklevel=3,
        )


def _same_numbers(a: ca.Function, b: ca.Function, trials: int = 3) -> bool:
    """Whether ``a`` and ``b`` give bit-identical outputs on random inputs of ``a``'s shapes."""
    rng = np.random.default_rng(0)
    for _ in range(trials):
        args = [rng.uniform(-3.0, 3.0, size=(a.size1_in(i), a.size2_in(i))) for i in range(a.n_in())]
        ra, rb = a.call(args), b.call(args)
        for x, y in zip(ra, rb, strict=True):
            if not np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True):
                return False
    return True


def _build(compiler: str, source: Path, library: Path) -> str | None:
    """Compile ``source`` into ``library`` (atomically: another process may be building the same);
    the compiler's complaint if it fails, else ``None``."""
    library.parent.mkdir(parents=True, exist_ok=True)
    partial = source.with_suffix(".so")
    run = subprocess.run(
        [compiler, *CFLAGS, str(source), "-o", str(partial)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    if run.returncode != 0:
        return f"{Path(compiler).name} failed: {run.stderr.strip()[:200]}"
    staged = library.parent / f".{library.name}.{os.getpid()}"
    shutil.copyfile(partial, staged)
    os.replace(staged, library)  # the last complete copy wins
    return None


def compiled(fn: ca.Function) -> ca.Function:
    """``fn`` as compiled C code (module docstring), or ``fn`` itself where that is not possible."""
    if os.environ.get("LEVELK_ACC_CODEGEN", "1").strip() == "0":
        return fn
    compiler = shutil.which(os.environ.get("CC", "cc"))
    if compiler is None:
        _warn("no C compiler: set $CC or install cc")
        return fn
    try:
        with tempfile.TemporaryDirectory(prefix="levelk-acc-cg-") as tmp:
            source = Path(tmp) / f"{fn.name()}.c"
            gen = ca.CodeGenerator(source.name, {"with_header": False})
            gen.add(fn)
            gen.generate(tmp + os.sep)
            key = hashlib.sha256(
                source.read_bytes() + "\0".join((compiler, *CFLAGS, ca.__version__)).encode()
            ).hexdigest()
            library = cache_folder() / f"{fn.name()}-{key[:24]}.so"
            for attempt in range(2):
                if not library.is_file():
                    failure = _build(compiler, source, library)
                    if failure is not None:
                        _warn(failure)
                        return fn
                try:
                    out = ca.external(fn.name(), str(library))
                    break
                except RuntimeError:
                    if attempt:
                        raise
                    library.unlink(missing_ok=True)  # unloadable (damaged?): build it again, once
    except (OSError, RuntimeError, subprocess.SubprocessError) as exc:
        _warn(f"{type(exc).__name__}: {exc}"[:200])
        return fn
    if not _same_numbers(fn, out):
        _warn(f"{library.name} does not reproduce the virtual machine's numbers")
        return fn
    return out


def bind_buffer(fn: ca.Function, args: list[np.ndarray], result: np.ndarray):
    """``fn`` evaluated in place on fixed arrays through CasADi's buffer interface: returns
    ``(buffer, evaluate)``; each ``evaluate()`` reads ``args`` and writes ``result`` (one output),
    with no conversions. The arrays are bound by memory, column-major as CasADi stores matrices, so
    they must be contiguous that way (1-D, or Fortran-ordered); keep ``buffer`` and them alive."""
    buffer, evaluate = fn.buffer()
    for i, arr in enumerate([*args, result]):
        flat = arr.reshape(-1, order="F")
        if not np.shares_memory(flat, arr):
            raise ValueError("bind_buffer: arrays must be 1-D or Fortran-contiguous (bound by memory)")
        if i < len(args):
            buffer.set_arg(i, memoryview(flat))
        else:
            buffer.set_res(0, memoryview(flat))
    return buffer, evaluate
