"""Per-key lanes (service.api.lanes) and the edge that keeps each key to them: one key's
burst waits its turn outside the app, first come first served, and never delays another key."""

from __future__ import annotations

import asyncio

import httpx

from service.api import lanes as lanes_mod
from service.api.edge import EdgeMiddleware
from service.api.lanes import Lane, Lanes
from service.settings import Settings

EVENT_TYPE = b"text/event-stream; charset=utf-8"


def run(coro):
    return asyncio.run(coro)


def test_a_key_holds_at_most_its_lanes_and_the_rest_go_in_order():
    async def main():
        lanes, entered, inside = Lanes(2), [], {"now": 0, "most": 0}

        async def request(i):
            assert await lanes.enter("a") is None
            entered.append(i)
            inside["now"] += 1
            inside["most"] = max(inside["most"], inside["now"])
            await asyncio.sleep(0.01)
            inside["now"] -= 1
            lanes.leave("a")

        await asyncio.gather(*(request(i) for i in range(10)))
        return lanes, entered, inside

    lanes, entered, inside = run(main())
    assert inside["most"] == 2 and entered == list(range(10))
    assert lanes.busy == {} and lanes.queues == {}  # nothing left behind


def test_another_key_enters_at_once_while_one_key_waits():
    async def main():
        lanes = Lanes(1)
        assert await lanes.enter("a") is None
        waiting = asyncio.ensure_future(lanes.enter("a"))
        await asyncio.sleep(0)
        assert not waiting.done()
        assert await asyncio.wait_for(lanes.enter("b"), 0.1) is None  # b does not queue behind a
        lanes.leave("a")
        assert await waiting is None  # handed over: a still holds one lane
        assert lanes.busy == {"a": 1, "b": 1}

    run(main())


def test_too_many_waiting_is_refused_and_a_long_wait_times_out():
    async def main():
        lanes = Lanes(1, waiting=2, wait_s=0.05)
        assert await lanes.enter("a") is None
        waiters = [asyncio.ensure_future(lanes.enter("a")) for _ in range(2)]
        await asyncio.sleep(0)
        assert await lanes.enter("a") == "full"
        assert await asyncio.gather(*waiters) == ["timeout", "timeout"]
        assert not lanes.queues["a"]  # the timed-out waiters are gone from the queue
        lanes.leave("a")
        assert lanes.busy == {}

    run(main())


def test_a_waiter_cancelled_as_its_lane_is_handed_over_leaks_no_lane():
    async def main():
        lanes = Lanes(1)
        assert await lanes.enter("a") is None
        first = asyncio.ensure_future(lanes.enter("a"))
        second = asyncio.ensure_future(lanes.enter("a"))
        await asyncio.sleep(0)
        lanes.leave("a")  # hands the lane to first ...
        first.cancel()  # ... which is cancelled before it runs
        try:
            got = await first  # wait_for may keep the result it already had (Python 3.11)
        except asyncio.CancelledError:
            got = "cancelled"
        if got is None:  # first holds the lane: second waits for it
            await asyncio.sleep(0.01)
            assert not second.done()
            lanes.leave("a")
        assert await asyncio.wait_for(second, 1) is None  # the lane went on, either way
        lanes.leave("a")
        assert lanes.busy == {}

    run(main())


def test_a_lane_is_released_at_the_end_of_the_body_after_a_mib_or_at_an_event_stream():
    lanes = Lanes(3)
    for key in ("page", "download", "stream"):
        assert run(lanes.enter(key)) is None
    page, download, stream = (Lane(lanes, k) for k in ("page", "download", "stream"))
    start = {"type": "http.response.start", "headers": [(b"content-type", b"text/html")]}
    page.watch(start)
    page.watch({"type": "http.response.body", "body": b"x" * 1000, "more_body": True})
    assert page.held
    page.watch({"type": "http.response.body", "body": b"", "more_body": False})
    assert not page.held
    download.watch(start)
    for _ in range(16):
        download.watch({"type": "http.response.body", "body": b"x" * 65536, "more_body": True})
    assert not download.held and download.sent == lanes_mod.LANE_BODY_BYTES
    stream.watch({"type": "http.response.start", "headers": [(b"Content-Type", b"text/event-stream; charset=utf-8")]})
    assert not stream.held
    stream.release()  # idempotent: the edge calls it again when the request ends
    assert lanes.busy == {}


def test_the_edge_keeps_a_burst_of_one_key_to_its_lanes(tmp_path):
    """Through the middleware, one key's 20 concurrent requests: never more than its lanes
    inside the app, all answered; the other key's request goes straight in."""
    settings = Settings(DATA_DIR=tmp_path, API_KEYS="alice:secret-a-1234567890,bob:secret-b-1234567890")
    settings.MAX_REQUESTS_IN_FLIGHT_PER_KEY = 3
    inside, release = {"alice": 0, "most": 0}, asyncio.Event()

    async def app(scope, receive, send):
        who = dict(scope["headers"]).get(b"authorization", b"")
        if b"secret-a" in who:
            inside["alice"] += 1
            inside["most"] = max(inside["most"], inside["alice"])
            await release.wait()
            inside["alice"] -= 1
        await send({"type": "http.response.start", "status": 200, "headers": []})
        await send({"type": "http.response.body", "body": b"ok"})

    edge = EdgeMiddleware(app, settings, refuse=None, problem=None)

    async def main():
        transport = httpx.ASGITransport(app=edge)
        async with httpx.AsyncClient(transport=transport, base_url="http://127.0.0.1") as c:
            alice = [
                asyncio.ensure_future(c.get("/v1/jobs", headers={"Authorization": "Bearer secret-a-1234567890"}))
                for _ in range(20)
            ]
            await asyncio.sleep(0.05)
            assert inside["alice"] == 3
            bob = await asyncio.wait_for(c.get("/v1/jobs", headers={"Authorization": "Bearer secret-b-1234567890"}), 1)
            assert bob.status_code == 200
            release.set()
            answers = await asyncio.gather(*alice)
        assert [r.status_code for r in answers] == [200] * 20 and inside["most"] == 3

    run(main())


def test_open_event_streams_hold_no_lane(tmp_path):
    """A key's event streams (open for as long as their jobs run) give their lanes back when
    they start: five of them with three lanes leave the key's next request free to go in."""
    settings = Settings(DATA_DIR=tmp_path, API_KEYS="alice:secret-a-1234567890")
    settings.MAX_REQUESTS_IN_FLIGHT_PER_KEY = 3
    hold = asyncio.Event()

    async def app(scope, receive, send):
        if scope["path"].endswith("/events"):
            await send({"type": "http.response.start", "status": 200, "headers": [(b"content-type", EVENT_TYPE)]})
            await send({"type": "http.response.body", "body": b"data: {}\n\n", "more_body": True})
            await hold.wait()
            await send({"type": "http.response.body", "body": b""})
            return
        await send({"type": "http.response.start", "status": 200, "headers": []})
        await send({"type": "http.response.body", "body": b"ok"})

    edge = EdgeMiddleware(app, settings, refuse=None, problem=None)
    key = {"Authorization": "Bearer secret-a-1234567890"}

    async def main():
        transport = httpx.ASGITransport(app=edge)
        async with httpx.AsyncClient(transport=transport, base_url="http://127.0.0.1") as c:
            streams = [asyncio.ensure_future(c.get(f"/v1/jobs/{k}/events", headers=key)) for k in range(5)]
            await asyncio.sleep(0.05)
            assert edge.lanes.busy == {}  # every stream gave its lane back at its start
            other = await asyncio.wait_for(c.get("/v1/jobs", headers=key), 1)
            assert other.status_code == 200
            hold.set()
            await asyncio.gather(*streams)

    run(main())
