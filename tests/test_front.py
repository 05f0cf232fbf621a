"""The front page (issue 22) in headless Chromium against a real server with local workers,
every request beyond the server aborted, once in open mode and once with two keys: open `/`,
upload a small cloud through the file input with two parameters changed, watch it succeed,
open the datasheet and the viewer from the page's links (not blank, no console error),
compare two analyses, see a bad parameter's 422 beside its field, and (with keys) not see
another key's jobs."""

from __future__ import annotations

import io

import numpy as np
import pytest
from helpers import offline_page
from PIL import Image
from service_helpers import KEYS, Server

from analysis.simulate import synthetic as sy

MIN_PIXEL_STD = 8.0  # a blank page is one colour
JOB_TIMEOUT_MS = 120_000


@pytest.fixture(scope="module", params=["open", "keys"])
def srv(request, tmp_path_factory):
    tmp = tmp_path_factory.mktemp(f"front-{request.param}")
    server = Server(tmp / "data", {"HBIM_WORKERS": "2"}, keys=request.param == "keys").start()
    spec = sy.preset("hexagon")[0]
    server.clouds = [
        sy.write_cloud(sy.generate(spec, sy.Sampling.als(density=250.0, seed=s)).points, tmp / f"epoch{s}.laz")
        for s in (7, 8)
    ]
    server.keyed = request.param == "keys"
    yield server
    server.stop()


def _page(browser, srv, who: str | None = "alice", width: int = 1280):
    ctx = browser.new_context(viewport={"width": width, "height": 1000})
    blocked, problems = [], []
    page = offline_page(ctx, lambda u: u.startswith(srv.url) or u.startswith("data:"), blocked, problems)
    page.on("dialog", lambda d: d.accept())
    assert page.goto(srv.url + "/").status == 200
    if srv.keyed:
        page.fill("#key-input", KEYS[who])
        page.click("#key-form button[type=submit]")
    page.wait_for_selector("#p-n_sides")
    return ctx, page, blocked, problems


def _not_blank(png: bytes) -> float:
    return float(np.asarray(Image.open(io.BytesIO(png)).convert("L"), dtype=float).std())


def _wait_for_count(page, selector: str, count: int) -> None:
    """Poll from Python: the page's CSP forbids the eval that wait_for_function needs."""
    for _ in range(JOB_TIMEOUT_MS // 250):
        if page.locator(selector).count() >= count:
            return
        page.wait_for_timeout(250)
    raise AssertionError(f"fewer than {count} of {selector}: {page.inner_text('main')}")


def _upload(page, cloud, tower: str) -> None:
    page.fill("#p-n_sides", "6")
    page.fill("#p-tower_id", tower)
    more = page.locator("details.more")
    if more.get_attribute("open") is None:
        more.locator("summary").click()
    page.select_option("#p-datasheet_pdf", "off")  # no print: the test opens datasheet.html, and a print is 2-3 s a job
    page.set_input_files("#file", str(cloud))
    page.click("#submit")


def test_upload_watch_open_and_compare(browser, srv):
    ctx, page, blocked, problems = _page(browser, srv)
    _upload(page, srv.clouds[0], "front-tower")
    page.wait_for_selector("#upload-progress:not([hidden])", state="attached", timeout=10_000)
    page.wait_for_selector("[data-job] [data-status=succeeded]", timeout=JOB_TIMEOUT_MS)
    card = page.locator("[data-job]").first
    assert "N = 6, tower front-tower" in card.inner_text()
    for link, selector in (("datasheet.html", "body"), ("viewer", "canvas")):
        with ctx.expect_page() as opened:
            card.locator(f'[data-link="{link}"]').click()
        tab = opened.value
        tab.wait_for_load_state("load")
        tab.wait_for_selector(selector, timeout=30_000)
        tab.wait_for_timeout(1500)
        assert _not_blank(tab.screenshot()) > MIN_PIXEL_STD, link
        assert "access=" in tab.url if srv.keyed else "access=" not in tab.url  # a read token, never the key
        assert KEYS["alice"] not in tab.url
    _upload(page, srv.clouds[1], "front-tower")
    _wait_for_count(page, "[data-job] [data-status=succeeded]", 2)
    page.click("#compare-submit")
    _wait_for_count(page, "[data-comparison] [data-status=succeeded], [data-comparison] [data-status=failed]", 1)
    cards = page.locator("[data-comparison]")
    assert cards.locator("[data-status=succeeded]").count() == 1, (cards.inner_text(), page.inner_text("main"))
    assert page.locator('[data-comparison] [data-link="comparison.html"]').count() == 1
    assert page.locator("#tower-list a", has_text="front-tower").count() == 1
    assert not problems, problems
    assert not blocked, blocked
    ctx.close()


def test_a_bad_parameter_is_shown_beside_its_field(browser, srv):
    ctx, page, blocked, problems = _page(browser, srv)
    page.fill("#p-n_sides", "2")
    page.set_input_files("#file", str(srv.clouds[0]))
    page.click("#submit")
    err = page.locator("#p-n_sides-err")
    err.wait_for(state="visible", timeout=20_000)
    assert "n_sides" in err.inner_text() and "3" in err.inner_text()
    assert page.locator('.param.invalid[data-name="n_sides"]').count() == 1
    ctx.close()


def test_another_key_sees_none_of_its_jobs(browser, srv):
    if not srv.keyed:
        pytest.skip("open mode has one owner")
    ctx, page, _, problems = _page(browser, srv, "bob", width=390)
    page.wait_for_timeout(1500)
    assert page.locator("[data-job]").count() == 0 and page.locator("#jobs-empty").is_visible()
    assert not problems, problems
    ctx.close()
