"""Run small dense linear algebra on one BLAS thread.

The matrices here are small (tens to a few hundred rows) and numerous; multi-threaded
OpenBLAS only adds synchronisation, and on a loaded machine its spinning threads made a
114 x 114 SVD take 0.35 s instead of 1 ms (measured).  Every public solver entry point is
wrapped with :func:`single_threaded`.  ``threadpoolctl`` is optional (the library itself
needs only numpy and scipy); without it the wrapper does nothing.
"""

from __future__ import annotations

import contextlib
import functools

try:
    from threadpoolctl import threadpool_limits
except ImportError:                                   # pragma: no cover
    threadpool_limits = None


def single_threaded(func):
    """Decorator: run ``func`` with BLAS limited to one thread (when possible)."""
    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        ctx = (threadpool_limits(limits=1, user_api="blas") if threadpool_limits
               else contextlib.nullcontext())
        with ctx:
            return func(*args, **kwargs)
    return wrapper
