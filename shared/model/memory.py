"""Keeping freed tensor memory in the process instead of handing it back to the kernel (glibc's malloc).

glibc serves every block of 32 MB or more (and, before its threshold has adapted, every one over 128 kB) with
its own ``mmap`` and unmaps it when freed, so the next tensor of that size faults in its pages again, 4 kB at a
time: a training step of the paper preset at batch 32 allocates and frees blocks of 67-135 MB by the dozen, and
spent about a quarter of its time in those faults (8 s of system time in two steps). With every block taken from
the heap and the heap never trimmed, freed blocks are reused as they are: the peak resident set grows a little
(fragmentation) and stays at the peak. A process opts in; nothing calls this on import.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools

_M_TRIM_THRESHOLD = -1
_M_MMAP_MAX = -4
_TRIM_NEVER = 2**31 - 1  # the largest value mallopt takes (an int): far above any heap top


@functools.cache
def retain_freed_memory() -> bool:
    """Make this process's malloc keep freed memory for reuse (no ``mmap`` per large block, no trimming).

    Returns whether it applied: ``False`` where the C library is not glibc (no ``mallopt``) or refused.
    """
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, TypeError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    return bool(mallopt(_M_MMAP_MAX, 0)) and bool(mallopt(_M_TRIM_THRESHOLD, _TRIM_NEVER))
