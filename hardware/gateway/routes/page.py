"""The live fleet page: one static HTML+JS file (``hardware/gateway/static/fleet.html``, package
data) that draws the drifters, their tracks and the signed set's regions from the operator API
(``/v1/fleet``, ``/v1/fleet/tracks``, ``/v1/fleet/regions``), polling it.

The page itself holds no data, so it is served without a token (a browser's address bar sends no
bearer header); every number on it comes from the JSON endpoints, which want the operator's
token as every operator endpoint does. The browser keeps the token in ``sessionStorage`` and
sends it as ``Authorization: Bearer``: it never appears in a URL the server sees, hence in no
access log (docs/fleet.md). The headers forbid framing, inline content from elsewhere and
caching.
"""

from __future__ import annotations

from functools import cache
from importlib import resources

from fastapi import APIRouter
from fastapi.responses import HTMLResponse

from hardware.gateway import client as paths

router = APIRouter(tags=["page"])

HEADERS = {
    "Content-Security-Policy": "default-src 'none'; script-src 'unsafe-inline'; style-src 'unsafe-inline'; "
                               "connect-src 'self'; img-src 'self' data:; base-uri 'none'; form-action 'none'; "
                               "frame-ancestors 'none'",
    "Referrer-Policy": "no-referrer",
    "X-Content-Type-Options": "nosniff",
    "Cache-Control": "no-store",
}


@cache
def page_html() -> str:
    """The page's one file, read from the installed package."""
    return resources.files("hardware.gateway").joinpath("static/fleet.html").read_text("utf-8")


@router.get(paths.FLEET_PAGE, response_class=HTMLResponse,
            responses={200: {"content": {"text/html": {}}, "description": "the fleet page (no data in it)"}})
def fleet_page() -> HTMLResponse:
    """The live fleet map: drifters, tracks and today's policy regions (needs an operator token,
    entered on the page)."""
    return HTMLResponse(page_html(), headers=HEADERS)
