"""The built book opens in a browser with its figures (run by .ci/run after `jupyter-book build book/`).

Headless Chromium (Debian package ``chromium``) loads the built index and chart pages; the test reads the
DOM after rendering and fails if a page shows an error, lacks its figures, or a figure file is missing or
empty, and checks that a screenshot of a chart page is not blank.
"""
from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.book

HTML = Path(__file__).resolve().parents[2] / "book" / "_build" / "html"
# chart pages and the least number of figures each must show
CHART_PAGES = {"verification.html": 2, "validation.html": 6, "performance.html": 2, "design.html": 3,
               "release_v1.html": 1}  # the state diagram of the campaign's runs (the store holds them)


def chromium() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    raise AssertionError("headless Chromium is needed for the book checks: apt-get install chromium")


def browser(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
                           "--virtual-time-budget=5000", *args], capture_output=True, text=True, timeout=120)


def rendered_dom(page: str) -> str:
    path = HTML / page
    assert path.is_file(), f"{path} is missing: build the book first (jupyter-book build book/)"
    out = browser("--dump-dom", path.as_uri())
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout


def figures(dom: str) -> list[Path]:
    sources = re.findall(r'<img[^>]*src="([^"]+\.png)"', dom)
    return [HTML / src for src in sources]


def test_index_renders_with_its_chapters():
    dom = rendered_dom("index.html")
    assert "Slit-check dams" in dom
    for page in ("model", "verification", "validation", "fidelity", "performance", "design", "release_v1"):
        assert f'href="{page}.html"' in dom, f"the index does not link {page}.html"


@pytest.mark.parametrize("page, least", sorted(CHART_PAGES.items()))
def test_chart_page_shows_its_figures(page, least):
    dom = rendered_dom(page)
    # an executed cell that raised shows a traceback block (myst-nb's ipythontb lexer)
    assert "highlight-ipythontb" not in dom and "Traceback (most recent call last)" not in dom
    found = figures(dom)
    assert len(found) >= least, f"{page} shows {len(found)} figures, expected at least {least}"
    for path in found:
        assert path.is_file() and path.stat().st_size > 5_000, f"figure {path.name} of {page} is missing or empty"


def test_screenshot_of_a_chart_page_is_not_blank(tmp_path):
    shot = tmp_path / "design.png"
    out = browser(f"--screenshot={shot}", "--window-size=1200,2400", (HTML / "design.html").as_uri())
    assert out.returncode == 0 and shot.is_file(), out.stderr[-2000:]
    import matplotlib.image

    pixels = matplotlib.image.imread(shot)[..., :3]
    # a blank or failed page is one flat colour; a page with text and charts has many distinct shades
    assert pixels.std() > 0.05
    assert len(np.unique((pixels * 255).astype(np.uint8).reshape(-1, 3), axis=0)) > 200
