"""Giving the API's freed memory back to the system after a burst of requests.

A burst (hundreds of clients that hold their connections, pages streamed to slow readers)
allocates buffers on the C heap; once the clients are gone Python frees them, but glibc keeps
the freed pages in its arenas for reuse, so the process's resident size stays at the burst's
high-water mark (measured: 12-14 MB left after 400 stalled viewer clients had closed, the heap's
objects flat). ``malloc_trim(0)`` hands the free pages of every arena back (madvise), which is
what a long-lived service shared by many callers needs: its resident size follows its load.

The C heap also keeps at most MALLOC_ARENAS arenas (glibc makes up to 8 per core, one per
thread that allocates at once, each keeping its own free pages: after a burst served by the
40 threads of the file pool the process crept by 1.5-3 MB a wave of 400 stalled viewers, trimmed
or not; with 2 arenas it settles after the second wave).

The trim runs on the event loop's thread pool once after each burst: when a whole TRIM_EVERY_S
has passed with no request begun, ended or in progress (a trim holds malloc's locks for some
milliseconds, and one during a burst would be undone at once). Health and readiness, which a
monitor polls all day, are not counted. A full collection goes first: a closed connection's protocol and transport
sit in reference cycles until one runs (after 3 waves of 400 stalled viewers, +2..+7 MB stayed
trimmed without it, +0.8..+2.6 MB with it; the collection of the API's ~90,000 objects takes
about 10 ms). On a C library without ``malloc_trim`` (musl, macOS) it does nothing.
"""

from __future__ import annotations

import asyncio
import gc
import logging
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

from analysis.core.heap import limit_arenas, malloc_trim

logger = logging.getLogger(__name__)

# How often the trimmer looks: a burst's memory is back within this (and a trim, 3-8 ms on a
# heap of 150 MB with 30,000 holes here, measured, costs nothing at this period).
TRIM_EVERY_S = 1.0
# The C heap's arenas: one per core of this 2-core machine's (measured above); the API's
# threads wait on files and sockets, not on malloc's locks.
MALLOC_ARENAS = 2


def limit_api_arenas() -> bool:
    """The API's cap of the C heap's arenas (before its threads start)."""
    return limit_arenas(MALLOC_ARENAS)


class Activity:
    """Requests served and in progress, counted by the API's edge (one event loop's)."""

    def __init__(self):
        self.served = 0
        self.in_progress = 0

    def begin(self) -> None:
        self.in_progress += 1

    def end(self) -> None:
        self.in_progress -= 1
        self.served += 1


async def trimmer(activity: Activity, every_s: float = TRIM_EVERY_S) -> None:
    """Trim once after each burst, when a whole period has passed with no request (until
    cancelled)."""
    trim = malloc_trim()
    if trim is None:
        logger.info("no malloc_trim in this C library: freed memory stays with the process")
        return
    loop = asyncio.get_running_loop()
    # a thread of its own, started now: not one of the request pool's, and what it costs is
    # paid at start-up, not by the first burst
    with ThreadPoolExecutor(1, thread_name_prefix="hbim-trim") as pool:
        await loop.run_in_executor(pool, _collect_and_trim, trim)
        trimmed_at = seen = activity.served
        while True:
            await asyncio.sleep(every_s)
            quiet = activity.served == seen and activity.in_progress == 0
            seen = activity.served
            if quiet and seen != trimmed_at:
                trimmed_at = seen
                await loop.run_in_executor(pool, _collect_and_trim, trim)


def _collect_and_trim(trim: Callable[[], int]) -> None:
    gc.collect()  # what the burst left in reference cycles (connections, their protocols) first
    trim()
