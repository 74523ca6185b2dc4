"""Loading the cached numba kernels without numba's whole-target refresh (``emdfx run``'s start-up).

numba's ``Cache.load_overload`` (0.5x-0.6x) refreshes the whole CPU target context before it
reads a cached kernel: it imports some 40 modules of lowering and typing registries
(``numba.np.arraymath``, ``numba.np.linalg`` and, for numba's BLAS check, ``scipy.linalg``) that
only a compilation uses. A cached kernel needs none of them, only numba's runtime (NRT) started:
the first call of a cached kernel in a fresh process took 0.26-0.29 s with the refresh and
0.03 s without it (480x270, ``docs/benchmarks.md``, session 11), with the same words.

:func:`fast_cache_loads` swaps in a ``load_overload`` that starts the runtime and reads the
cache; a cache miss still compiles through numba's own path, which refreshes the context itself
(``numba.core.compiler.compile_extra``), so nothing changes for a kernel not yet cached. The
pieces used here are numba's private ones: the swap is made only on the numba releases it was
checked on (:data:`CHECKED_NUMBA`) and if those pieces are there; otherwise numba is left as it
is (only slower to start).
"""

import contextlib
import threading

__all__ = ["fast_cache_loads", "CHECKED_NUMBA"]

#: numba releases (major, minor) whose ``Cache.load_overload`` was read and tested for the swap.
CHECKED_NUMBA = frozenset({(0, 68)})

_lock = threading.Lock()
_depth = [0]
_saved = []


def _fast_load_overload(self, sig, target_context):
    from numba.core.runtime import rtsys

    rtsys.initialize(target_context)   # what the refresh does first; the cached code allocates through it
    with self._guard_against_spurious_io_errors():
        return self._load_overload(sig, target_context)


@contextlib.contextmanager
def fast_cache_loads():
    """Within this block (any thread), cached numba kernels load without the target refresh."""
    try:
        import numba
        from numba.core import caching
        from numba.core.runtime import rtsys  # noqa: F401
        release = tuple(int(v) for v in numba.__version__.split(".")[:2])
        usable = release in CHECKED_NUMBA and all(
            hasattr(caching.Cache, n) for n in ("load_overload", "_load_overload", "_guard_against_spurious_io_errors"))
    except (ImportError, ValueError):     # no numba pieces, or a version string not understood
        usable = False
    if not usable:
        yield
        return
    with _lock:
        if _depth[0] == 0:
            _saved.append(caching.Cache.load_overload)
            caching.Cache.load_overload = _fast_load_overload
        _depth[0] += 1
    try:
        yield
    finally:
        with _lock:
            _depth[0] -= 1
            if _depth[0] == 0:
                caching.Cache.load_overload = _saved.pop()
