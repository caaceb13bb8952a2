"""Generated C code of the miner's hot functions, compiled and called through ctypes.

The simulation's right-hand side calls the generated ``kinematics`` and ``dynamics6``
40 000 times per 20 s record (RK4, 2 ms).  As numpy code each call costs about 1 ms
whatever the batch size up to ~64 cases (numpy's per-operation overhead on ~450 cse'd
lines), which makes small batches expensive.  The same cse'd expressions printed as C
(``sympy.printing.c``, a loop over the batch) cost microseconds per case.

:func:`c_function` prints the C text from the sympy expressions (at derivation time, next
to the numpy text, both cached on disk); :func:`load` compiles it once with the system's
C compiler (``$CC``, default ``cc``; ``-O2``, no ``-ffast-math``: the evaluation order
and rounding are C's ordinary IEEE arithmetic) into the cache directory and returns
callables with the numpy functions' signature.  Without a compiler the numpy code is
used (``MINER_BACKEND=numpy`` forces it, ``MINER_BACKEND=c`` refuses to fall back).
"""

from __future__ import annotations

import ctypes
import hashlib
import logging
import os
import platform
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

#: functions compiled to C: name -> number of outputs per case
C_FUNCTIONS = {"kinematics": 12, "dynamics6": 42}


def c_function(name, exprs, q_names, p_names, load_names):
    """C text of ``void name(long B, const double *q, const double *u, const double *p,
    const double *loads, double *out)`` (row-major arrays, one case per row)."""
    import sympy as sp
    from sympy.printing.c import C99CodePrinter
    flat = [sp.sympify(x) for x in exprs]
    repl, red = sp.cse(flat, symbols=sp.numbered_symbols("x"), optimizations="basic")
    pr = C99CodePrinter()
    nq, npar, nl, nout = len(q_names), len(p_names), len(load_names), len(flat)
    lines = [f"void {name}(long B, const double *Q, const double *U, const double *PP, "
             "const double *LL, double *OUT) {",
             "  for (long b = 0; b < B; ++b) {",
             f"    const double *q = Q + {nq} * b, *u = U + {nq} * b, *pp = PP + {npar} * b, "
             f"*ll = LL + {nl} * b;",
             f"    double *o = OUT + {nout} * b;"]
    for i in range(nq):
        lines.append(f"    const double q{i} = q[{i}], u{i} = u[{i}];")
    for i, n in enumerate(p_names):
        lines.append(f"    const double {n} = pp[{i}];")
    for i, n in enumerate(load_names):
        lines.append(f"    const double {n} = ll[{i}];")
    for s, x in repl:
        lines.append(f"    const double {s} = {pr.doprint(x)};")
    for k, x in enumerate(red):
        lines.append(f"    o[{k}] = {pr.doprint(x)};")
    lines += ["  }", "}"]
    return "\n".join(lines) + "\n"


# -ffp-contract=off: no fused multiply-adds (GCC fuses by default on aarch64), so the
# C code rounds as numpy's does operation by operation
_CFLAGS = ["-O2", "-ffp-contract=off", "-shared", "-fPIC"]


def _compile(src: str, directory: Path) -> Path | None:
    cc = os.environ.get("CC", "cc")
    # the library depends on the source, the compiler, its flags and the machine
    ident = "\n".join([src, cc, " ".join(_CFLAGS), platform.machine(), platform.system()])
    key = hashlib.sha256(ident.encode()).hexdigest()[:16]
    lib = directory / f"miner_c_{key}.so"
    if lib.exists():
        return lib
    if shutil.which(cc.split()[0] if cc.split() else cc) is None:
        log.info("no C compiler (%s): the miner uses its numpy code", cc)
        return None
    try:
        directory.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=directory) as tmp:
            c = Path(tmp) / "miner.c"
            c.write_text(src)
            out = Path(tmp) / "miner.so"
            subprocess.run(cc.split() + _CFLAGS + ["-o", str(out), str(c), "-lm"],
                           check=True, capture_output=True, timeout=300)
            os.replace(out, lib)      # atomic: concurrent workers see a whole library
    except (subprocess.SubprocessError, OSError) as err:
        log.warning("compiling the miner's C code into %s failed (%s): using numpy "
                    "(about 6x slower per case)", directory, err)
        return None
    return lib


class CFunction:
    """A compiled batched function with the numpy version's signature
    ``f(q, u, p, loads) -> ndarray, shape (B, n_out)``."""

    def __init__(self, lib, name: str, n_out: int):
        self.name, self.n_out = name, n_out
        self._f = getattr(lib, name)
        self._f.restype = None
        self._f.argtypes = [ctypes.c_long] + [ctypes.c_void_p] * 5

    def __call__(self, q, u, p, loads):
        q = np.ascontiguousarray(q, dtype=float)
        B = q.shape[0]
        u = np.ascontiguousarray(np.broadcast_to(u, q.shape), dtype=float)
        p = np.ascontiguousarray(np.broadcast_to(p, (B, np.shape(p)[-1])), dtype=float)
        loads = np.ascontiguousarray(np.broadcast_to(loads, (B, np.shape(loads)[-1])),
                                     dtype=float)
        out = np.empty((B, self.n_out))
        self._f(B, q.ctypes.data, u.ctypes.data, p.ctypes.data, loads.ctypes.data,
                out.ctypes.data)
        return out


    def bound(self, q, u, p, loads):
        """A no-argument callable evaluating the function on these very arrays (filled
        in place by the caller between calls) into one output array it returns each
        time: the per-call cost is then the ctypes call alone."""
        arrays = (q, u, p, loads)
        B = q.shape[0]
        for a in arrays:
            if not (isinstance(a, np.ndarray) and a.dtype == np.float64 and a.ndim == 2
                    and a.flags.c_contiguous and a.shape[0] == B):
                raise ValueError(f"{self.name}.bound: needs C-contiguous float64 arrays "
                                 f"with {B} rows")
        out = np.empty((B, self.n_out))
        args = (B,) + tuple(a.ctypes.data for a in arrays) + (out.ctypes.data,)
        f = self._f

        def call():
            f(*args)
            return out

        call.arrays = arrays + (out,)          # keeps the buffers alive with the callable
        return call


def load(src: str, directory: Path) -> dict | None:
    """Compile ``src`` (cached in ``directory``) and return ``{name: CFunction}``, or
    None when no compiler is available or ``MINER_BACKEND=numpy``."""
    backend = os.environ.get("MINER_BACKEND", "auto").lower()
    if backend == "numpy":
        return None
    lib_path = _compile(src, directory)
    if lib_path is None:
        if backend == "c":
            raise RuntimeError("MINER_BACKEND=c but the miner's C code could not be compiled")
        return None
    try:
        lib = ctypes.CDLL(str(lib_path))
        return {n: CFunction(lib, n, k) for n, k in C_FUNCTIONS.items()}
    except (OSError, AttributeError) as err:      # a damaged or foreign library
        if backend == "c":
            raise RuntimeError(f"MINER_BACKEND=c but {lib_path} cannot be loaded: "
                               f"{err}") from err
        log.warning("the miner's compiled code %s cannot be loaded (%s): using numpy",
                    lib_path, err)
        return None
