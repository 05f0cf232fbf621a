"""The C heap of a process that runs the analysis or serves it (glibc's malloc; elsewhere a no-op).

glibc gives a thread that allocates while another holds the main arena an arena of its own
(up to 8 per core), and each arena keeps the pages freed in it for reuse. The analysis's
allocating threads are few and allocate large blocks: the LAZ decoder's (lazrs) and the
compiled passes' (:mod:`analysis.core.jit`), the voxel grid's parts growing in them. With an
arena each, what one thread freed was not reused by the next stage's: the CLI on the shuffled
LAS 1.4 export of 9.1M points peaked at 610 MB with glibc's default arenas, 599 with 2, 546
with 1 (two runs each, no slower); after the read the process held 498 MiB with the default,
423 with one arena. The API's threads wait on files and sockets, and after a burst it hands its
freed pages back (``malloc_trim``, :mod:`service.api.memory`).

The cap binds only the arenas made after it, and a forked child inherits its parent's (glibc
hands them to the child's threads): the CLI sets it before its threads start
(``service.cli.entry``), a worker before its own allocate (``service.runs.runner.warm_up``,
Celery's ``worker_init`` in its main process), so that the analysis's forked child has one;
the child inherits the cap itself too (it is the C library's state), so it sets nothing.
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable

ANALYSIS_ARENAS = 1  # a process that analyses (the CLI, a job's forked child): measured above
M_ARENA_MAX = -8  # glibc's mallopt parameter (malloc.h)


def _libc():
    """The process's own symbols, the C library's among them (no search for its file:
    ``ctypes.util.find_library`` takes 10 ms, a fiftieth of the CLI's start)."""
    try:
        return ctypes.CDLL(None)
    except (OSError, TypeError):  # TypeError: a platform without dlopen(NULL)
        return None


def limit_arenas(arenas: int = ANALYSIS_ARENAS) -> bool:
    """Cap the C heap's arenas (glibc's mallopt; before the threads that allocate start);
    False where the C library has no mallopt."""
    mallopt = getattr(_libc(), "mallopt", None)
    if mallopt is None:
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return bool(mallopt(M_ARENA_MAX, arenas))


def flush_stdio() -> None:
    """Flush the C library's own output buffers (what C code printed to a piped stdout), as a
    normal exit does; nothing where the library has no fflush."""
    fflush = getattr(_libc(), "fflush", None)
    if fflush is not None:
        fflush.argtypes, fflush.restype = [ctypes.c_void_p], ctypes.c_int
        fflush(None)


def malloc_trim() -> Callable[[], int] | None:
    """glibc's malloc_trim(0) (every arena's free pages handed back), or None where the C
    library has none."""
    trim = getattr(_libc(), "malloc_trim", None)
    if trim is None:
        return None
    trim.argtypes, trim.restype = [ctypes.c_size_t], ctypes.c_int
    return lambda: trim(0)
