"""Large blocks served from the heap and kept there while IPOPT runs (glibc), so MUMPS reuses its workspace.

MUMPS allocates its factorization workspace anew at every factorization. glibc serves blocks that large
with ``mmap``, so each factorization maps fresh pages that the kernel must zero and fault in, one by one:
on gait2392 that was about 7% of a dynamic solve's CPU time (system time, page faults). With ``mmap``
off and no trimming of the heap's top, a freed workspace stays in the heap and the next factorization
reuses it. The settings hold only while the block runs; afterwards they are restored and the free memory
is handed back to the system (``malloc_trim``). Where the C library is not glibc nothing changes.
"""

from __future__ import annotations

import ctypes
from contextlib import contextmanager
from typing import Iterator

# mallopt parameters and glibc's defaults (malloc.h)
_M_TRIM_THRESHOLD, _M_MMAP_MAX = -1, -4
_DEFAULT_TRIM_THRESHOLD, _DEFAULT_MMAP_MAX = 128 * 1024, 65536
#: Trim threshold while the block runs: never give the heap's top back (int: mallopt takes one).
_NO_TRIM = 2**31 - 1


def _glibc() -> ctypes.CDLL | None:
    """The process's C library when it is glibc (it has ``mallopt`` and ``malloc_trim``), else None."""
    try:
        libc = ctypes.CDLL(None)
        libc.gnu_get_libc_version  # noqa: B018 - only glibc has it
        libc.mallopt.argtypes, libc.mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
        libc.malloc_trim.argtypes, libc.malloc_trim.restype = [ctypes.c_size_t], ctypes.c_int
        return libc
    except (OSError, AttributeError):
        return None


_LIBC = _glibc()


@contextmanager
def reused_heap() -> Iterator[None]:
    """Inside the block every allocation comes from the heap and freed memory stays there for reuse."""
    if _LIBC is None:
        yield
        return
    _LIBC.mallopt(_M_MMAP_MAX, 0)
    _LIBC.mallopt(_M_TRIM_THRESHOLD, _NO_TRIM)
    try:
        yield
    finally:
        _LIBC.mallopt(_M_MMAP_MAX, _DEFAULT_MMAP_MAX)
        _LIBC.mallopt(_M_TRIM_THRESHOLD, _DEFAULT_TRIM_THRESHOLD)
        _LIBC.malloc_trim(0)
