"""Plain helpers the tests share (fixtures are in conftest.py)."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
REAL_CLOUDS = ROOT.parent / "shared" / "data" / "real-clouds"


def angle_diff(a: float, b: float) -> float:
    """|a - b| for angles in degrees, wrapped."""
    return abs((a - b + 180.0) % 360.0 - 180.0)


def offline_page(ctx, allowed, blocked: list, problems: list):
    """A new page of the Playwright context ``ctx`` that may fetch only what ``allowed(url)``
    admits: every other request is aborted and its URL put in ``blocked``; console errors and
    page errors go to ``problems``."""

    def gate(route):
        u = route.request.url
        if allowed(u):
            route.continue_()
        else:
            blocked.append(u)
            route.abort()

    ctx.route("**/*", gate)
    page = ctx.new_page()
    page.on("console", lambda m: problems.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: problems.append(str(e)))
    return page
