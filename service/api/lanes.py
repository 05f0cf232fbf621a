"""Per-key lanes: at most HBIM_MAX_REQUESTS_IN_FLIGHT_PER_KEY requests of one key are inside
the app at once; the key's next requests wait their turn outside it, first come first served,
on the event loop, costing a future each.

Why: every request costs the event loop 2-7 ms of Python (routing, dependencies, the response,
a thread hop per 64 KiB of a file; measured one at a time: health 1.7 ms, a job listing 4.1,
history.html 7.1), and the loop serves its ready callbacks in turn. Without lanes, 96 page
requests of one key arriving together put 96 requests' callbacks, and up to 40 pool threads
contending for the GIL, ahead of every other caller's; with lanes the loop interleaves at most
8 of one key's requests with everyone else's, whatever that key sends.

A request holds its lane until its response is sent, or until LANE_BODY_BYTES of it are (a
long download then streams on at the client's pace, outside the lanes), or until an event
stream starts (those are bounded by MAX_EVENT_STREAMS_PER_KEY); an upload's body streams
under its own slots (MAX_UPLOADS_PER_KEY) and takes no lane.
"""

from __future__ import annotations

import asyncio
import collections

# The lanes per key are HBIM_MAX_REQUESTS_IN_FLIGHT_PER_KEY (8: a browser opens up to 6
# connections per host, Chromium's limit, so one person's page, its polls, downloads and
# figures, never waits on itself).
# Waiting costs a future and the request's scope (about a KiB); a key with more than this many
# requests waiting gets 429 at once (its own clients are flooding it).
MAX_WAITING_PER_KEY = 256
# A request that waits longer than this for a lane gets 503 with Retry-After: its key's lanes
# are held by its own slow or stalled requests.
LANE_WAIT_S = 30.0
# A response releases its lane after this much of its body: a page (up to a few hundred KiB)
# is sent inside its lane; a model or a viewer (MBs) streams on at the client's pace.
LANE_BODY_BYTES = 1 << 20
EVENT_STREAM = b"text/event-stream"


class Lanes:
    """The lanes of every key (one event loop's; not thread-safe, and need not be)."""

    def __init__(self, per_key: int, waiting: int = MAX_WAITING_PER_KEY, wait_s: float = LANE_WAIT_S):
        self.per_key, self.waiting, self.wait_s = per_key, waiting, wait_s
        self.busy: dict[str, int] = {}
        self.queues: dict[str, collections.deque[asyncio.Future]] = {}

    async def enter(self, key: str) -> str | None:
        """Take one of ``key``'s lanes, waiting for it if need be: None once it is taken,
        else why not ("full": too many waiting; "timeout": waited LANE_WAIT_S)."""
        queue = self.queues.setdefault(key, collections.deque())
        if self.busy.get(key, 0) < self.per_key and not queue:
            self.busy[key] = self.busy.get(key, 0) + 1
            return None
        if len(queue) >= self.waiting:
            return "full"
        turn = asyncio.get_running_loop().create_future()
        queue.append(turn)
        try:
            await asyncio.wait_for(turn, self.wait_s)  # leave() hands its lane over: busy stays
        except TimeoutError:
            self._forget(key, turn)
            return "timeout"
        except BaseException:  # the request was cancelled while it waited
            if turn.done() and not turn.cancelled():
                self.leave(key)  # the lane was handed over as it went: pass it on
            else:
                self._forget(key, turn)
            raise
        return None

    def leave(self, key: str) -> None:
        """Give a lane back: to the key's first waiter, else to the pool."""
        queue = self.queues.get(key)
        while queue:
            turn = queue.popleft()
            if not turn.done():
                turn.set_result(None)
                return
        self.busy[key] -= 1
        if not self.busy[key]:
            del self.busy[key]
            self.queues.pop(key, None)

    def _forget(self, key: str, turn: asyncio.Future) -> None:
        queue = self.queues.get(key)
        if queue is not None and turn in queue:
            queue.remove(turn)


class Lane:
    """One request's lane: ``release()`` gives it back once (at the end of the response, after
    LANE_BODY_BYTES of it, or when an event stream starts), and ``watch(message)`` decides
    from what the app sends."""

    def __init__(self, lanes: Lanes, key: str):
        self.lanes, self.key, self.sent, self.held = lanes, key, 0, True

    def release(self) -> None:
        if self.held:
            self.held = False
            self.lanes.leave(self.key)

    def watch(self, message) -> None:
        if not self.held:
            return
        if message["type"] == "http.response.start":
            types = [v for k, v in message.get("headers", []) if k.lower() == b"content-type"]
            if types and types[0].startswith(EVENT_STREAM):
                self.release()
        elif message["type"] == "http.response.body":
            self.sent += len(message.get("body", b""))
            if not message.get("more_body", False) or self.sent >= LANE_BODY_BYTES:
                self.release()
