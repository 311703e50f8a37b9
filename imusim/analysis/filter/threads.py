"""The one-BLAS-thread rule that keeps the filter's small matrices fast on a busy machine."""

from __future__ import annotations

import contextlib

__all__ = ["one_blas_thread"]


def _openblas_thread_controls():
    """(get, set) of the number of threads of every OpenBLAS loaded in this process (Linux).

    numpy and scipy each bring their own OpenBLAS, whose symbols carry a build prefix and
    suffix (``scipy_openblas_set_num_threads64_``): every such pair found is returned.
    """
    import ctypes

    try:
        with open("/proc/self/maps", encoding="utf-8") as f:
            paths = {line.split()[-1] for line in f if "openblas" in line.lower()}
    except OSError:
        return []
    controls = []
    for path in sorted(p for p in paths if p.startswith("/")):
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for prefix in ("", "scipy_"):
            for suffix in ("", "_", "64_"):
                get = getattr(lib, f"{prefix}openblas_get_num_threads{suffix}", None)
                put = getattr(lib, f"{prefix}openblas_set_num_threads{suffix}", None)
                if get is not None and put is not None:
                    controls.append((get, put))
                    break
            else:
                continue
            break
    return controls


@contextlib.contextmanager
def one_blas_thread():
    """Run with one OpenBLAS thread, and restore the counts after.

    The filter's matrices are 20 to 30 wide (the Van Loan exponential 40 to 60), where BLAS
    threads cost more than they give, and on a busy machine far more (measured: the Van Loan
    exponential 70 times slower with two threads on two loaded cores).  Best effort: where no
    OpenBLAS is found (another BLAS, another system) nothing changes.
    """
    saved = []
    try:
        for get, put in _openblas_thread_controls():
            saved.append((put, int(get())))
            put(1)
    except (OSError, ValueError, AttributeError):
        pass
    try:
        yield
    finally:
        for put, n in saved:
            put(n)
