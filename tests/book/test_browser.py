"""The book's website in a real browser: headless Debian Chromium driven by selenium.

The built book comes from the session's ``smoke_book`` fixture (``tests/conftest.py``): a fresh
temporary build of this session, never a stale ``build/smoke``, its site built once by Sphinx with
warnings as errors (``SmokeBook.site``). The ``browser`` marker makes conftest collect these tests
last, so they find the chapters the chapter tests built; run alone, the fixture builds the smoke book
first. Two kinds of test:

* a small chapter made here the way the book makes its pages (a notebook executed by nbclient, its
  page built by :func:`clsafe.book.pages.build_site`) holding a figure, a GIF and a meshcat scene --
  it checks the viz helpers survive the notebook -> site chain, and calibrates the "scene is not
  blank" measure against an empty scene;
* the built smoke site: the sidebar lists every chapter of book.toml, "next" leads from chapter 00 to
  01, the search finds "Lagrangian" in chapter 01, an equation renders as MathJax output, the API page
  of ``clsafe.support`` lists ``learn_support_in_subareas``, every chapter page loads with no
  JavaScript error and no request to a host other than 127.0.0.1, every ``<img>`` has loaded, and
  every meshcat scene draws something. Screenshots go to ``screenshots/`` in that build folder.

Everything has a hard time limit (page load, script, polling loops, the http server).
Needs ``/usr/bin/chromium`` and ``/usr/bin/chromedriver`` (Debian ``chromium`` and
``chromium-driver``; ``make test`` installs them where it can).
"""

from __future__ import annotations

import contextlib
import functools
import http.server
import io
import os
import re
import shutil
import socketserver
import tempfile
import threading
import time
from pathlib import Path
from typing import Iterator

import numpy as np
import pytest

from clsafe import book as _book

pytestmark = pytest.mark.browser

ROOT = Path(__file__).resolve().parents[2]
CHROMIUM = "/usr/bin/chromium"
CHROMEDRIVER = "/usr/bin/chromedriver"

PAGE_LOAD_TIMEOUT = 90.0   # seconds; chapter pages carry inline scenes of ~1 MB each
WAIT_TIMEOUT = 20.0        # images loaded, canvas present, scene drawn
BLANK_THRESHOLD = 4.0      # detrended grey-level std of a scene screenshot (see scene_detail)


# ---------------------------------------------------------------------------- infrastructure
def _require_chromium() -> None:
    missing = [p for p in (CHROMIUM, CHROMEDRIVER) if not os.path.exists(p)]
    if missing:
        pytest.fail(f"missing {missing}: install Debian's browser with "
                    "`apt-get install -y chromium chromium-driver` (make test does this as root)", pytrace=False)


@pytest.fixture(scope="module")
def driver():
    _require_chromium()
    from selenium import webdriver
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    profile = tempfile.mkdtemp(prefix="clsafe-chromium-")
    opts = Options()
    opts.binary_location = CHROMIUM
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                "--disable-background-networking", "--disable-component-update", "--disable-sync",
                "--no-first-run", "--no-default-browser-check", "--enable-unsafe-swiftshader",
                "--window-size=1280,1600", f"--user-data-dir={profile}"):
        opts.add_argument(arg)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    service = Service(CHROMEDRIVER, log_output=os.path.join(profile, "chromedriver.log"))
    drv = webdriver.Chrome(service=service, options=opts)
    try:
        drv.set_page_load_timeout(PAGE_LOAD_TIMEOUT)
        drv.set_script_timeout(30)
        drv.implicitly_wait(0)
        yield drv
    finally:
        drv.quit()
        shutil.rmtree(profile, ignore_errors=True)


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args) -> None:  # keep pytest output clean
        pass


@contextlib.contextmanager
def serve(directory: Path) -> Iterator[str]:
    """Serve ``directory`` on a free localhost port in a thread; stopped on exit."""
    handler = functools.partial(_QuietHandler, directory=str(directory))
    socketserver.TCPServer.allow_reuse_address = True
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    httpd.timeout = 5
    thread = threading.Thread(target=httpd.serve_forever, kwargs={"poll_interval": 0.1}, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{httpd.server_address[1]}"
    finally:
        httpd.shutdown()
        httpd.server_close()
        thread.join(timeout=10)


def _wait(predicate, timeout: float, what: str, interval: float = 0.2):
    deadline = time.monotonic() + timeout
    last = None
    while time.monotonic() < deadline:
        last = predicate()
        if last:
            return last
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what} (last: {last!r})")


#: Console entries that are not the book's errors: http.server's favicon 404, and MathJax 2's web-font probe,
#: which loads a font named MathJax_Blank from about:blank by design (Chromium logs it as a CORS failure).
BENIGN = ("favicon.ico", "Access to font at 'about:blank'", "about:blank - Failed to load resource")


def severe_errors(drv) -> list[str]:
    """SEVERE console entries since the last call, less the :data:`BENIGN` ones."""
    return [e["message"] for e in drv.get_log("browser")
            if e.get("level") == "SEVERE" and not any(b in e.get("message", "") for b in BENIGN)]


_EXTERNAL_JS = """
const origin = location.origin;
const local = u => !u || u.startsWith(origin) || u.startsWith('data:') || u.startsWith('blob:')
                  || u.startsWith('about:') || u.startsWith('javascript:');
const els = Array.from(document.querySelectorAll(
    'script[src], link[href]:not([rel~="canonical"]), img[src], iframe[src], source[src], video[src], audio[src]'));
const attrs = els.map(e => e.src || e.href).filter(u => !local(u));
const requests = performance.getEntriesByType('resource').map(r => r.name).filter(u => !local(u));
return Array.from(new Set(attrs.concat(requests)));
"""

_IMAGES_JS = "return Array.from(document.images).map(i => [i.src.slice(0, 80), i.complete, i.naturalWidth]);"


def images_loaded(drv) -> list:
    """``[src, complete, naturalWidth]`` of every ``<img>``, once all have finished loading (bounded)."""
    def ready():
        imgs = drv.execute_script(_IMAGES_JS)
        return ("done", imgs) if all(complete for _, complete, _ in imgs) else None

    return _wait(ready, WAIT_TIMEOUT, "every <img> to finish loading")[1]


def scene_detail(png: bytes) -> float:
    """How much a screenshot shows beyond a vertical background gradient.

    Grey levels with each row's median removed (meshcat's background is a top-to-bottom
    gradient, constant along rows), then their standard deviation. An empty scene scores
    about 0; floor, hazards and regions score well above :data:`BLANK_THRESHOLD`.
    """
    from PIL import Image

    grey = np.asarray(Image.open(io.BytesIO(png)).convert("L"), dtype=np.float64)
    return float((grey - np.median(grey, axis=1, keepdims=True)).std())


def check_scenes(drv, shots: Path, stem: str, min_detail: float | None = BLANK_THRESHOLD,
                 wait: float = WAIT_TIMEOUT) -> list[float]:
    """For every meshcat iframe: switch in, find its canvas, screenshot it, measure it."""
    from selenium.webdriver.common.by import By

    frames = drv.find_elements(By.CSS_SELECTOR, "iframe.clsafe-scene")
    details = []
    for i, frame in enumerate(frames):
        drv.execute_script("arguments[0].scrollIntoView({block: 'center'});", frame)
        drv.switch_to.frame(frame)
        try:
            canvas = _wait(lambda: drv.find_elements(By.TAG_NAME, "canvas"), wait, f"the canvas of scene {i} in {stem}")[0]
            size = drv.execute_script("return [arguments[0].width, arguments[0].height];", canvas)
            assert size[0] > 0 and size[1] > 0, f"scene {i} of {stem}: canvas has size {size}"
            # meshcat's "Open Controls" panel floats over the canvas: hide it so only the drawing is measured
            drv.execute_script("document.querySelectorAll('.dg').forEach(e => e.style.visibility = 'hidden');")
            best, png = 0.0, b""
            deadline = time.monotonic() + wait
            while True:  # the first frames may not be drawn yet: poll, bounded
                png = canvas.screenshot_as_png
                best = max(best, scene_detail(png))
                if (min_detail is not None and best > min_detail) or time.monotonic() > deadline:
                    break
                time.sleep(0.5)
        finally:
            drv.switch_to.default_content()
        shots.mkdir(parents=True, exist_ok=True)
        (shots / f"{stem}_scene{i}.png").write_bytes(png)
        details.append(best)
        if min_detail is not None:
            assert best > min_detail, (f"scene {i} of {stem} looks blank: detail {best:.2f} <= {min_detail} "
                                       f"(screenshot {shots / f'{stem}_scene{i}.png'})")
    return details


def check_page(drv, url: str, shots: Path, stem: str) -> dict:
    """Load a page and check console, network, images and scenes; returns what it saw."""
    drv.get_log("browser")  # drop entries of earlier pages
    drv.get(url)
    _wait(lambda: drv.execute_script("return document.readyState") == "complete", WAIT_TIMEOUT, f"{stem} to load")
    imgs = images_loaded(drv)
    broken = [src for src, _, w in imgs if not w]
    assert not broken, f"{stem}: images that did not load (naturalWidth 0): {broken}"
    scenes = check_scenes(drv, shots, stem)
    shots.mkdir(parents=True, exist_ok=True)
    drv.save_screenshot(str(shots / f"{stem}.png"))
    external = drv.execute_script(_EXTERNAL_JS)
    assert not external, f"{stem} is not readable offline: it loads {external}"
    errors = severe_errors(drv)
    assert not errors, f"{stem}: JavaScript errors in the console: {errors}"
    return {"images": len(imgs), "scenes": scenes}


# ---------------------------------------------------------------------------- a page made here
def _fake_chapter(folder: Path) -> Path:
    """Execute a notebook that shows a figure, a GIF and a scene; build its page as the book does (the site)."""
    import nbformat
    from nbclient import NotebookClient

    from clsafe.book.pages import build_site

    out = folder / "build"
    (folder / "notebooks").mkdir(parents=True)
    out.mkdir()
    (folder / "book.toml").write_text(
        '[book]\ntitle = "A test book"\nauthors = ["t"]\ndescription = "d"\nsrc = "notebooks"\n\n[clsafe]\n'
        'chapters = [{ file = "00_chapter.ipynb", timeout = 60 }]\n\n[clsafe.defaults]\n\n'
        '[clsafe.profiles.standard]\ndescription = "st"\n')
    setup = (
        "import numpy as np\n"
        "from clsafe.envs.layout import Layout\n"
        "from clsafe.support.formula import Formula\n"
        "from clsafe import viz\n"
        "layout = Layout(np.array([[0.5, 0.5], [-1.0, 1.0], [1.2, -1.0]]), 0.4, (-2, -2, 2, 2))\n"
        "chi = Formula.cnf([[1, 0, 0], [-1, 0, -1], [0, 1, 0], [0, -1, -1]], [(0, 1, 2, 3)])\n"
        f"OUT = {str(out)!r}\n"
    )
    cells = [
        nbformat.v4.new_markdown_cell("# A test chapter\n\nWith math $x^2$."),
        nbformat.v4.new_code_cell(setup),
        nbformat.v4.new_code_cell("viz.save_figure(viz.plot_formula(chi, layout), 'formula', directory=OUT)"),
        nbformat.v4.new_code_cell(
            "frames = [np.full((32, 32, 3), v, np.uint8) for v in (0, 128, 255)]\n"
            "viz.show_gif(viz.save_gif(frames, OUT + '/episode.gif'))"),
        nbformat.v4.new_code_cell("viz.layout_scene(layout, chi, trajectories=[layout.sample_safe(30, 0)],"
                                  " goal=(1.5, 1.5), robot=(-1.5, -1.5)).iframe(height=360)"),
        # what a scene that failed to draw looks like: background only (calibrates the blank check)
        nbformat.v4.new_code_cell("from clsafe.viz.scene import Scene\nblank = Scene('blank')\n"
                                  "blank['/Grid'].set_property('visible', False)\n"
                                  "blank['/Axes'].set_property('visible', False)\nblank.iframe(height=200)"),
    ]
    nb = nbformat.v4.new_notebook(cells=cells)
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nbformat.write(nb, folder / "notebooks" / "00_chapter.ipynb")
    env_backup = {k: os.environ.get(k) for k in ("MPLBACKEND", "PYTHONPATH")}
    os.environ["MPLBACKEND"] = "Agg"  # as clsafe.book.run_book sets it for the chapters
    os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env_backup["PYTHONPATH"]]))
    try:
        NotebookClient(nb, kernel_name="python3", timeout=180, resources={"metadata": {"path": str(folder)}}).execute()
    finally:
        for k, v in env_backup.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    nbformat.write(nb, out / "00_chapter.ipynb")
    tiny = _book.load_book(folder / "book.toml")
    build_site(tiny, tiny.profile("standard"), out, strict=True)
    return out / "00_chapter.html"


def test_viz_outputs_survive_the_notebook_html_chain(driver, tmp_path):
    page = _fake_chapter(tmp_path)
    html = page.read_text()
    assert html.count('class="clsafe-scene"') == 2 and "data:image/gif;base64," in html
    assert re.search(r'<img[^>]+src="_images/[^"]+\.png"', html)  # save_figure's PNG, as a file of the site
    with serve(page.parent) as base:
        seen = check_page_allowing_blank(driver, f"{base}/{page.name}", tmp_path / "shots")
    assert seen["images"] == 2  # the figure and the GIF
    real, empty = seen["scenes"]
    assert real > BLANK_THRESHOLD, f"the layout scene should show detail, got {real:.2f}"
    assert empty < BLANK_THRESHOLD, f"an empty scene must count as blank, got {empty:.2f} (threshold too low)"


def check_page_allowing_blank(drv, url: str, shots: Path) -> dict:
    """Like :func:`check_page`, but measures the scenes without asserting (for calibration)."""
    drv.get_log("browser")
    drv.get(url)
    _wait(lambda: drv.execute_script("return document.readyState") == "complete", WAIT_TIMEOUT, "the page to load")
    imgs = images_loaded(drv)
    assert all(w for _, _, w in imgs), imgs
    details = check_scenes(drv, shots, "chapter", min_detail=None, wait=6.0)
    external = drv.execute_script(_EXTERNAL_JS)
    assert not external, f"the test page loads {external}"
    assert not severe_errors(drv)
    return {"images": len(imgs), "scenes": details}


def test_the_page_checks_can_fail(driver, tmp_path):
    """The checks catch a JavaScript error inside a scene-like iframe, a broken image and a network asset."""
    (tmp_path / "js.html").write_text('<html><body><iframe srcdoc="&lt;script&gt;notDefined()&lt;/script&gt;">'
                                      "</iframe></body></html>")
    (tmp_path / "img.html").write_text('<html><body><img src="missing.png" alt="x"></body></html>')
    (tmp_path / "cdn.html").write_text('<html><body><link rel="stylesheet" href="https://example.invalid/a.css">'
                                       "</body></html>")
    with serve(tmp_path) as base:
        with pytest.raises(AssertionError, match="notDefined"):
            check_page(driver, f"{base}/js.html", tmp_path / "shots", "js")
        with pytest.raises(AssertionError, match="did not load"):
            check_page(driver, f"{base}/img.html", tmp_path / "shots", "img")
        with pytest.raises(AssertionError, match="not readable offline"):
            check_page(driver, f"{base}/cdn.html", tmp_path / "shots", "cdn")


# ---------------------------------------------------------------------------- the built smoke book
BOOK = _book.load_book(ROOT / "book.toml")


@pytest.fixture(scope="module")
def built_book(smoke_book) -> Path:
    """The session's smoke book, every chapter built (those the chapter tests ran are reused), and its site."""
    results = smoke_book.run_all()
    failed = [name for name, r in results.items() if not r.ok]
    assert not failed, f"chapters failed to build, see tests/book/test_chapters.py: {failed}"
    site = smoke_book.site()  # Sphinx with -W: a warning fails here
    assert not (site.failed or site.stale or site.missing), site
    return smoke_book.build


@pytest.fixture(scope="module")
def book_url(built_book) -> Iterator[str]:
    with serve(built_book) as base:
        yield base


def _open(drv, url: str, what: str) -> None:
    drv.get_log("browser")  # drop entries of earlier pages
    drv.get(url)
    _wait(lambda: drv.execute_script("return document.readyState") == "complete", WAIT_TIMEOUT, f"{what} to load")


def _hrefs(drv, css: str) -> list[str]:
    from selenium.webdriver.common.by import By

    return [a.get_attribute("href") for a in drv.find_elements(By.CSS_SELECTOR, css)]


def _page(href: str) -> str:
    """``http://127.0.0.1:PORT/api/x.html#frag`` -> ``api/x.html``."""
    return href.split("#", 1)[0].split("?", 1)[0].split("/", 3)[-1]


def test_sidebar_lists_every_chapter(driver, built_book, book_url):
    _open(driver, f"{book_url}/index.html", "the landing page")
    linked = {_page(h) for h in _hrefs(driver, ".bd-sidebar-primary nav a")}
    missing = [c.file for c in BOOK.chapters if f"{c.stem}.html" not in linked]
    assert not missing, f"the sidebar does not link these chapters of book.toml: {missing} (it links {sorted(linked)})"
    assert "api/index.html" in linked
    text = driver.find_element("css selector", "article").text
    assert "make book" in text and "make test" in text  # the two commands
    assert "Summary of the results" in text and "Environment-1" in text  # results.md's Summary table
    (built_book / "screenshots").mkdir(parents=True, exist_ok=True)
    driver.save_screenshot(str(built_book / "screenshots" / "index.png"))
    assert not driver.execute_script(_EXTERNAL_JS)
    assert not severe_errors(driver)


def test_next_goes_from_chapter_00_to_01(driver, book_url):
    from selenium.webdriver.common.by import By

    first, second = BOOK.chapters[0].stem, BOOK.chapters[1].stem
    _open(driver, f"{book_url}/{first}.html", first)
    nxt = driver.find_element(By.CSS_SELECTOR, "a.right-next")
    driver.execute_script("arguments[0].scrollIntoView({block: 'center'});", nxt)
    nxt.click()
    _wait(lambda: _page(driver.current_url) == f"{second}.html", WAIT_TIMEOUT, f"'next' to open {second}")
    prev = _hrefs(driver, "a.left-prev")
    assert [_page(h) for h in prev] == [f"{first}.html"]


def test_search_finds_lagrangian_in_chapter_01(driver, book_url):
    _open(driver, f"{book_url}/search.html?q=Lagrangian", "the search page")
    chapter = f"{BOOK.chapters[1].stem}.html"
    found = _wait(lambda: [_page(h) for h in _hrefs(driver, "#search-results a")], WAIT_TIMEOUT,
                  "search results for 'Lagrangian'")
    assert chapter in found, f"the search for 'Lagrangian' does not list {chapter}: {found}"
    assert not driver.execute_script(_EXTERNAL_JS)
    assert not severe_errors(driver)


def test_an_equation_renders_with_mathjax_offline(driver, book_url):
    stem = BOOK.chapters[1].stem  # the first agent: Eq. 4.3 and 4.4
    _open(driver, f"{book_url}/{stem}.html", stem)
    rendered = _wait(lambda: driver.execute_script(
        "return window.MathJax && MathJax.Hub && MathJax.Hub.queue.pending === 0 && MathJax.Hub.queue.running === 0"
        " && document.querySelectorAll('span.MathJax, div.MathJax_Display').length"), WAIT_TIMEOUT,
        "MathJax to typeset the page")
    assert rendered > 0
    assert not driver.find_elements("css selector", ".MathJax_Error, merror"), "MathJax reports a TeX error"
    served = driver.execute_script("return performance.getEntriesByType('resource').map(r => r.name)"
                                   ".filter(u => u.includes('/_static/mathjax/'))")
    assert served, "MathJax did not come from the site's _static/mathjax/"
    assert not driver.execute_script(_EXTERNAL_JS), "a request left 127.0.0.1"
    assert not severe_errors(driver)


def test_api_page_of_support_lists_learn_support_in_subareas(driver, book_url):
    from selenium.webdriver.common.by import By

    _open(driver, f"{book_url}/api/clsafe.support.html", "the API page of clsafe.support")
    listed = [a.text for a in driver.find_elements(By.CSS_SELECTOR, "table a.reference code, table a.reference")]
    assert "learn_support_in_subareas" in listed, listed
    entry = driver.find_elements(By.ID, "clsafe.support.learn_support_in_subareas")
    assert entry, "the page has no entry for clsafe.support.learn_support_in_subareas"
    assert "§5.2.1" in entry[0].find_element(By.XPATH, "..").text  # its thesis reference
    assert not severe_errors(driver)


def test_chapter_source_is_a_download(driver, built_book, book_url):
    import nbformat

    stem = BOOK.chapters[1].stem
    _open(driver, f"{book_url}/{stem}.html", stem)
    links = [_page(h) for h in _hrefs(driver, "a[href$='.ipynb']")]
    assert f"_sources/{stem}.ipynb" in links, links
    nb = nbformat.read(built_book / "_sources" / f"{stem}.ipynb", as_version=4)
    assert any(c.get("outputs") for c in nb.cells if c.cell_type == "code"), "the download has no outputs"


@pytest.mark.parametrize("chapter", [c.stem for c in BOOK.chapters])
def test_chapter_page_in_browser(driver, built_book, book_url, chapter):
    assert (built_book / f"{chapter}.html").exists(), f"{chapter}.html was not built"
    check_page(driver, f"{book_url}/{chapter}.html", built_book / "screenshots", chapter)


def test_book_embeds_a_meshcat_scene(built_book):
    built = [c.stem for c in BOOK.chapters if (built_book / f"{c.stem}.html").exists()]
    missing = [c.stem for c in BOOK.chapters if c.stem not in built]
    assert not missing, f"chapters not built: {missing}"
    pages = [stem for stem in built
             if 'class="clsafe-scene"' in (built_book / f"{stem}.html").read_text(encoding="utf-8", errors="replace")]
    assert pages, ("no chapter shows the 3D scene: end a cell with clsafe.viz.layout_scene(...) "
                   "(or its .iframe()) in the chapter on the learned support")
