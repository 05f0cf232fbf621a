"""Comparisons and a tower's history through a real server (uvicorn over loopback, two API
keys; local workers and SQLite, then Celery workers and PostgreSQL): a comparison is a job
(202, status, events, files), another key sees nothing (404), bad pairs are refused with the
reason (422), an analysis that a comparison uses cannot be deleted (409) until the comparison is,
and the history lists the
epochs of one tower with their trend, flagged where a change passes 2 sigma."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
from contract import COMPARISON_FILES
from helpers import offline_page
from PIL import Image
from service_helpers import KEYS, CeleryWorker, Server, celery_env, postgres_database, submit, wait

from analysis.simulate import synthetic as sy

TOWER = "route-tower"
SEG = [120.0, 126.0, 131.0]
PARAMS = {"n_sides": 6, "segment_bounds": SEG, "tower_id": TOWER, "datasheet_pdf": "off"}


def _cloud(tmp, name: str, seed: int, spec=None):
    spec = spec or sy.preset("hexagon")[0]
    syn = sy.generate(spec, sy.Sampling.als(density=250.0, seed=seed))
    return sy.write_cloud(syn.points, tmp / f"{name}.laz")


@pytest.fixture(scope="module", params=["local", "celery"])
def srv(request, tmp_path_factory):
    """A real server with local workers, and the same with Celery workers and PostgreSQL."""
    tmp = tmp_path_factory.mktemp(f"cmp-routes-{request.param}")
    data, env, drop, worker = tmp / "data", {}, None, None
    if request.param == "celery":
        url, drop = postgres_database()
        env = {"HBIM_QUEUE": "celery", "HBIM_DATABASE_URL": url, **celery_env(), "HBIM_DATA_DIR": str(data)}
    server = Server(data, env).start()
    if request.param == "celery":
        data.mkdir(parents=True, exist_ok=True)
        worker = CeleryWorker({**server.env, "HBIM_DATA_DIR": str(data)}, data / "celery.log").start()
    clouds = {"e1": _cloud(tmp, "e1", 7), "e2": _cloud(tmp, "e2", 8)}
    spec8 = sy.preset("gediminas")[0]
    clouds["octagon"] = _cloud(tmp, "octagon", 7, spec8)
    jobs = {}
    with server.client("alice") as c:
        for name, params in (
            ("e1", PARAMS),
            ("e2", PARAMS),
            ("one_segment", {**PARAMS, "segment_bounds": [120.0, 131.0]}),
            ("octagon", {"n_sides": 8, "segment_bounds": [float(z) for z in spec8.bounds], "datasheet_pdf": "off"}),
        ):
            r = submit(c, clouds.get(name, clouds["e1"]), params)
            assert r.status_code == 202, r.text
            jobs[name] = r.json()["id"]
        for name, jid in jobs.items():
            assert wait(c, jid)["status"] == "succeeded", name
    server.jobs, server.clouds = jobs, clouds
    yield server
    if worker:
        worker.stop()
    server.stop()
    if drop:
        drop()


def _compare(c, a, b, **kw):
    return c.post("/v1/comparisons", json={"a": a, "b": b, **kw})


def test_comparison_is_a_job_with_files(srv):
    j = srv.jobs
    with srv.client("alice") as c:
        r = _compare(c, j["e1"], j["e2"], threshold_m=0.05)
        assert r.status_code == 202, r.text
        cmp = r.json()
        assert cmp["status"] == "queued" and r.headers["location"] == f"/v1/comparisons/{cmp['id']}"
        assert (cmp["a"], cmp["b"], cmp["threshold_m"]) == (j["e1"], j["e2"], 0.05)
        with c.stream("GET", f"/v1/comparisons/{cmp['id']}/events") as ev:
            assert ev.headers["content-type"].startswith("text/event-stream")
            last = None
            for line in ev.iter_lines():
                if line.startswith("data: "):
                    last = json.loads(line[6:])
        assert last["status"] == "succeeded", last
        done = c.get(f"/v1/comparisons/{cmp['id']}").json()
        assert set(done["artifacts"]) == COMPARISON_FILES and done["progress"] == 1.0
        items = {a["name"]: a for a in c.get(f"/v1/comparisons/{cmp['id']}/artifacts").json()["items"]}
        assert items["comparison.csv"]["media_type"].startswith("text/csv")
        assert items["comparison-fig15.svg"]["media_type"] == "image/svg+xml"
        data = c.get(items["comparison.json"]["url"]).json()
        assert data["n_sides"] == 6 and len(data["segments"]) == 2 and data["inputs"] == {"a": j["e1"], "b": j["e2"]}
        assert data["cloud_to_cloud"]["threshold_m"] == 0.05 and 0 < data["cloud_to_cloud"]["fraction_within"] <= 1
        assert data["m3c2"]["core_points"] > 500 and data["registration"]["walls_used"] >= 8
        assert items["changes.bcfzip"]["media_type"] == "application/zip"
        assert c.get(items["m3c2.csv"]["url"]).text.startswith(
            "x,y,z,x_pcse,y_pcse,segment,wall,distance_m,lod95_m,significant"
        )
        page = c.get(items["comparison.html"]["url"])
        assert page.headers["content-type"].startswith("text/html") and 'id="fig-17"' in page.text
        listed = c.get("/v1/comparisons").json()
        assert cmp["id"] in [x["id"] for x in listed["items"]]
        assert cmp["id"] not in [x["id"] for x in c.get("/v1/jobs").json()["items"]]
        assert c.get(f"/v1/jobs/{cmp['id']}").status_code == 404  # a comparison is not an analysis job
        job = c.get(f"/v1/jobs/{j['e1']}").json()
        assert {"datasheet.html", "datasheet-pcse.svg"} <= set(job["artifacts"])  # the job's datasheet
        assert "datasheet.pdf" not in job["artifacts"]  # datasheet_pdf off
    with srv.client("bob") as other:
        assert other.get(f"/v1/comparisons/{cmp['id']}").status_code == 404
        assert other.get(f"/v1/comparisons/{cmp['id']}/artifacts/comparison.json").status_code == 404
        assert other.delete(f"/v1/comparisons/{cmp['id']}").status_code == 404
        assert cmp["id"] not in [x["id"] for x in other.get("/v1/comparisons").json()["items"]]
        r = _compare(other, j["e1"], j["e2"])  # alice's jobs are not bob's to compare
        assert r.status_code == 404 and "a: no job" in r.json()["detail"]


def test_identical_comparisons_are_computed_once(srv):
    """Twenty identical requests at once (issue 19) make one comparison: one 202, the others 200
    with it; other parameters are another comparison; another key's is its own."""
    from concurrent.futures import ThreadPoolExecutor

    j = srv.jobs

    def post(_):
        with srv.client("alice") as c:
            return _compare(c, j["e2"], j["e1"], threshold_m=0.04)

    with ThreadPoolExecutor(20) as pool:
        answers = list(pool.map(post, range(20)))
    assert sorted(r.status_code for r in answers) == [200] * 19 + [202]
    assert len({r.json()["id"] for r in answers}) == 1
    with srv.client("alice") as c:
        other = _compare(c, j["e2"], j["e1"], threshold_m=0.03)
        assert other.status_code == 202 and other.json()["id"] != answers[0].json()["id"]
        listed = [x for x in c.get("/v1/comparisons", params={"limit": 100}).json()["items"] if x["a"] == j["e2"]]
        assert sorted(x["threshold_m"] for x in listed) == [0.03, 0.04]


@pytest.mark.parametrize(
    "pair, status, words",
    [
        (("e1", "octagon"), 422, "N = 6 and N = 8"),
        (("e1", "one_segment"), 422, "2 and 1 segments"),
        (("e1", "e1"), 422, "the same analysis"),
    ],
)
def test_bad_pairs_are_refused_with_the_reason(srv, pair, status, words):
    with srv.client("alice") as c:
        r = _compare(c, srv.jobs[pair[0]], srv.jobs[pair[1]])
        assert r.status_code == status, r.text
        body = r.json()
        assert r.headers["content-type"].startswith("application/problem+json")
        assert body["code"] == "bad_pair" and words in body["detail"], body


def test_an_analysis_without_sigmas_is_refused_before_it_ends(srv):
    """An analysis submitted with uncertainty off has no sigmas to compare against: refused
    at once, while it is still queued or running, with the side and the remedy."""
    with srv.client("alice") as c:
        r = submit(c, srv.clouds["e1"], {**PARAMS, "uncertainty": "off"})
        assert r.status_code == 202, r.text
        answer = _compare(c, srv.jobs["e1"], r.json()["id"])
        assert answer.status_code == 422 and answer.json()["code"] == "bad_pair", answer.text
        assert "analysis b ran with uncertainty off" in answer.json()["detail"]
        c.delete(f"/v1/jobs/{r.json()['id']}")


def test_malformed_comparisons(srv):
    with srv.client("alice") as c:
        assert _compare(c, "0" * 32, srv.jobs["e1"]).status_code == 404
        assert _compare(c, "nothex", srv.jobs["e1"]).status_code == 422
        assert _compare(c, srv.jobs["e1"], srv.jobs["e2"], threshold_m=0).status_code == 422
        assert _compare(c, srv.jobs["e1"], srv.jobs["e2"], extra=1).status_code == 422
    with srv.client(None) as anon:
        assert _compare(anon, srv.jobs["e1"], srv.jobs["e2"]).status_code == 401


def test_a_compared_analysis_is_kept_until_the_comparison_goes(srv, tmp_path):
    with srv.client("alice") as c:
        # an older survey, uploaded last: the history puts it first
        r = submit(c, _cloud(tmp_path, "e3", 9), {**PARAMS, "datasheet_pdf": "on", "survey_date": "2019-06-01"})
        done = wait(c, r.json()["id"])
        e3 = done["id"]
        # the worker's analysis child prints the datasheet too (Chromium above its memory cap)
        assert "datasheet.pdf" in done["artifacts"], done["artifacts"]
        pdf = c.get(f"/v1/jobs/{e3}/artifacts/datasheet.pdf")
        assert pdf.headers["content-type"] == "application/pdf" and pdf.content.startswith(b"%PDF")
        cmp = _compare(c, srv.jobs["e1"], e3).json()
        refused = c.delete(f"/v1/jobs/{e3}")
        assert refused.status_code == 409 and cmp["id"] in refused.json()["detail"]
        assert c.get(f"/v1/jobs/{e3}/artifacts/report.json").status_code == 200  # nothing was removed
        epochs = c.get(f"/v1/towers/{TOWER}/history").json()["epochs"]
        assert epochs[0]["job"] == e3 and epochs[0]["date"] == "2019-06-01T00:00:00.000Z"
        assert "2019-06-01" in c.get(f"/v1/jobs/{e3}/artifacts/datasheet.html").text
        assert wait_comparison(c, cmp["id"])["status"] == "succeeded"
        assert c.delete(f"/v1/comparisons/{cmp['id']}").status_code == 204
        assert c.get(f"/v1/comparisons/{cmp['id']}").status_code == 404
        assert c.delete(f"/v1/jobs/{e3}").status_code == 204


def wait_comparison(c, cid: str, timeout: float = 180.0) -> dict:
    return wait(c, cid, timeout, kind="comparisons")


def test_tower_history(srv):
    j = srv.jobs
    with srv.client("alice") as c:
        h = c.get(f"/v1/towers/{TOWER}/history")
        assert h.status_code == 200, h.text
        body = h.json()
        jobs = [e["job"] for e in body["epochs"]]
        assert jobs[:3] == [j["e1"], j["e2"], j["one_segment"]]  # by date; octagon has its own tower_id
        assert [e["comparable"] for e in body["epochs"][:3]] == [True, True, False]
        assert "segments" in body["epochs"][2]["reason"]
        dv = [s for s in body["series"] if s["quantity"] == "dv_deg" and s["segment"] == 1][0]
        assert [p["job"] for p in dv["points"]][:2] == [j["e1"], j["e2"]]
        first, second = dv["points"][:2]
        assert first["change"] is None and second["change"] == pytest.approx(second["value"] - first["value"])
        assert second["significant"] == (abs(second["change"]) > 2 * second["change_sigma"])
        keys = {s["quantity"] for s in body["series"]}
        assert {"dv_deg", "hz_deg", "dz_top_left_m", "t_mm[0]"} <= keys
        page = c.get(f"/v1/towers/{TOWER}/history.html")
        assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
        assert 'id="fig-trend"' in page.text and "<script" not in page.text
        assert c.get("/v1/towers/no-such-tower/history").status_code == 404
    with srv.client("bob") as other:
        assert other.get(f"/v1/towers/{TOWER}/history").status_code == 404
        assert other.get(f"/v1/towers/{TOWER}/history.html").status_code == 404


def test_two_fresh_uploads_compared_at_once(srv, tmp_path):
    """The 'two uploads' way: submit both clouds and the comparison at once; it waits for the
    analyses, then runs. A pair told bad by its parameters is refused at once."""
    with srv.client("alice") as c:
        ids = [submit(c, _cloud(tmp_path, name, seed), PARAMS).json()["id"] for name, seed in (("f1", 11), ("f2", 12))]
        r = _compare(c, *ids)
        assert r.status_code == 202, r.text
        octagon_params = submit(c, _cloud(tmp_path, "f3", 13), {**PARAMS, "n_sides": 8}).json()["id"]
        bad = _compare(c, ids[0], octagon_params)
        assert bad.status_code == 422 and "N = 6 and N = 8" in bad.json()["detail"]
        done = wait_comparison(c, r.json()["id"])
        assert done["status"] == "succeeded", done
        assert all(c.get(f"/v1/jobs/{i}").json()["finished_at"] <= done["started_at"] for i in ids)
        assert c.delete(f"/v1/comparisons/{done['id']}").status_code == 204
        for i in (*ids, octagon_params):
            wait(c, i)
            assert c.delete(f"/v1/jobs/{i}").status_code == 204


def test_comparison_of_a_failing_analysis_fails_with_its_reason(srv, tmp_path):
    rng = np.random.default_rng(3)
    flat = np.column_stack([rng.uniform(0, 20, 50_000), rng.uniform(0, 20, 50_000), rng.normal(0, 0.01, 50_000)])
    with srv.client("alice") as c:
        bad = submit(
            c,
            sy.write_cloud(flat + [582000.0, 6061000.0, 120.0], tmp_path / "flat.laz"),
            {"n_sides": 6, "datasheet_pdf": "off"},
        ).json()["id"]
        r = _compare(c, srv.jobs["e1"], bad)
        assert r.status_code == 202, r.text
        done = wait_comparison(c, r.json()["id"])
        assert wait(c, bad)["status"] == "failed"
        assert done["status"] == "failed" and bad in done["error"]["message"], done
        assert _compare(c, srv.jobs["e1"], bad).status_code == 409  # failed: refused at once now
        assert c.delete(f"/v1/comparisons/{done['id']}").status_code == 204
        assert c.delete(f"/v1/jobs/{bad}").status_code == 204


# a figure is drawn when its screenshot's grey levels spread at least this much (0-255), as the
# datasheet's page test
MIN_PIXEL_STD = 20.0


def _figures_drawn(browser, url: str, figure_ids: tuple[str, ...], server_url: str) -> None:
    """Open ``url`` as the server serves it (its CSP and headers) in headless Chromium with every
    request outside the server aborted: each figure is there as inline SVG and not blank, no
    console error (a CSP violation is one), nothing fetched elsewhere."""
    ctx = browser.new_context(
        viewport={"width": 1100, "height": 1400}, extra_http_headers={"Authorization": f"Bearer {KEYS['alice']}"}
    )
    blocked, problems = [], []
    page = offline_page(ctx, lambda u: u.startswith(server_url) or u.startswith("data:"), blocked, problems)
    assert page.goto(url).status == 200
    page.wait_for_load_state("load")
    for fig_id in figure_ids:
        el = page.locator(f"#{fig_id} svg")
        assert el.count() == 1, fig_id
        grey = np.asarray(Image.open(io.BytesIO(el.screenshot())).convert("L"), dtype=float)
        assert grey.std() > MIN_PIXEL_STD, (fig_id, grey.std())
    assert not problems, problems
    assert not blocked, blocked
    ctx.close()


def test_comparison_and_history_pages_in_chromium(srv, browser):
    """comparison.html (Fig. 15, 16, 17), history.html (the trends) and a job's datasheet.html as
    a browser shows them from the server: inline, not downloaded, and with a CSP that lets
    their inline styles draw the figures."""
    j = srv.jobs
    with srv.client("alice") as c:
        r = _compare(c, j["e1"], j["e2"])
        assert r.status_code in (200, 202), r.text  # 200: the first test's identical comparison
        assert wait_comparison(c, r.json()["id"])["status"] == "succeeded"
        items = {a["name"]: a for a in c.get(f"/v1/comparisons/{r.json()['id']}/artifacts").json()["items"]}
    _figures_drawn(browser, srv.url + items["comparison.html"]["url"], ("fig-15", "fig-16", "fig-17"), srv.url)
    # the history shows the epoch's M3C2 map against the epoch before: the comparison just run
    _figures_drawn(browser, f"{srv.url}/v1/towers/{TOWER}/history.html", ("fig-trend", f"fig-map-{j['e2']}"), srv.url)
    _figures_drawn(
        browser,
        f"{srv.url}/v1/jobs/{j['e1']}/artifacts/datasheet.html",
        ("fig-pcse", "fig-axis", "fig-plan", "fig-edges"),
        srv.url,
    )
