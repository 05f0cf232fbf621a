"""numba for the few passes over every point (internal).

The analysis fits on bounded samples; what must touch every point (the voxel grid while
reading, the final assignment of the points to walls and cells) is a compiled loop that
releases the GIL, run on both cores by threads over row ranges. Threads, not numba's
``parallel=True``: the service forks the analysis into a child process, and a thread pool
started in a parent does not survive a fork. The process keeps one ``ThreadPoolExecutor``,
made at its first pass and forgotten in a forked child (``os.register_at_fork``), which makes
its own. Compiled code is cached next to the sources (or in ``NUMBA_CACHE_DIR``), so only the
first run on a machine compiles (``make setup`` warms the cache: ``python -m analysis.warm``).
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor, wait

import numba

# Worker threads of a pass: the cores the process may use, at most this many (the product's
# reference machine has 2; beyond 4 the passes are memory-bound).
MAX_THREADS = 4
# A range shorter than this is not split (thread start-up is ~50 us; a point costs ~20-150 ns, so a
# half of 50,000 points is 0.5-4 ms of work): the wall planes' passes over a segment's 100,000-
# 400,000 sample points run on both cores (at 200,000 they did not: wall_planes 0.70 -> 0.62 s at 10M).
# The passes that sum per range (the wall planes' moments, the final pass's cells) and the voxel grid's
# parts (one per thread) make the last bits of a result depend on the machine's core count.
MIN_RANGE = 50_000


def jit(fn):
    """Compile ``fn`` in nopython mode, GIL released, cached on disk."""
    return numba.njit(cache=True, nogil=True, error_model="numpy")(fn)


def inline(fn):
    """:func:`jit` for a per-point helper of a pass: inlined into its caller by numba, not
    called. A called helper receives its arrays as structs (and their reference counts) at
    every point; the surface rule alone took 0.72 s called, 0.37-0.42 s inlined, for 7.4M
    points on one core. numba's cache knows a caller by its own file only: after an edit of an
    inlined helper in another module, clear the callers' caches (``__pycache__/*.nbi``, or
    ``NUMBA_CACHE_DIR``) before measuring; a fresh clone compiles everything."""
    return numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")(fn)


def threads() -> int:
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        cores = os.cpu_count() or 1
    return max(1, min(MAX_THREADS, cores))


def ranges(m: int, parts: int | None = None, min_range: int = MIN_RANGE) -> list[tuple[int, int]]:
    """[start, stop) ranges covering 0..m, one per thread, none shorter than ``min_range``
    (one for a short range)."""
    parts = threads() if parts is None else parts
    parts = max(1, min(parts, m // min_range))
    step = -(-m // parts) if m else 0
    return [(s, min(s + step, m)) for s in range(0, m, step)] if m else [(0, 0)]


_POOL_PREFIX = "hbim-pass"
_pool: ThreadPoolExecutor | None = None
_pool_size = 0
_pool_lock = threading.Lock()


def _forget_pool() -> None:
    """In a forked child: the parent's pool threads are not there, so the child makes its own."""
    global _pool, _pool_size, _pool_lock
    _pool, _pool_size, _pool_lock = None, 0, threading.Lock()


os.register_at_fork(after_in_child=_forget_pool)


def _workers(n: int) -> ThreadPoolExecutor:
    """The process's pool, with at least ``n`` threads. A pool per call cost ~0.6 ms a call in
    thread starts (a 10M-point text cloud makes ~220 calls, a LAS one ~50); this one ~30 us."""
    global _pool, _pool_size
    with _pool_lock:
        if _pool is None or _pool_size < n:  # a larger pool replaces it; the old one's threads end when idle
            _pool_size = max(n, threads())
            _pool = ThreadPoolExecutor(max_workers=_pool_size, thread_name_prefix=_POOL_PREFIX)
        return _pool


def run(fn, spans: list[tuple[int, int]]) -> list:
    """``fn(start, stop)`` for every span, on threads when there are several; results in order.
    Every span has ended before a result or a span's exception comes back (a span still running
    would write into the caller's arrays after it). Called from one of the pool's own threads,
    the spans run one after the other in it (a pass waiting on the pool from inside it could
    wait for ever)."""
    if len(spans) == 1 or threading.current_thread().name.startswith(_POOL_PREFIX):
        return [fn(*s) for s in spans]
    pool = _workers(len(spans))
    running = [pool.submit(fn, *s) for s in spans]
    wait(running)
    return [f.result() for f in running]
