"""The dashboard in headless Chromium (Debian's `chromium`, driven by Playwright) against a real
`scar3d serve` on SQLite: log in with a site's read key, the sites and version pages (thumbnails
loaded), a finished batch job's page (screenshot; the overlays are drawn where the masks are),
downloads, the viewer link, wrong keys and other sites' pages."""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlparse

import httpx
import numpy as np
import pytest
from PIL import Image

from service.api.dashboard import CONFIG
from service.client import Client
from service.images import ADDITION_RGB, MASK_ON, REMOVAL_RGB
from tests.conftest import SyntheticSite
from tests.service.conftest import Server, admin, wait_job
from tests.service.test_http import _bundle_zip, _files, _key

pytestmark = pytest.mark.slow

CHROMIUM = os.environ.get("SCAR3D_TEST_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]  # fmt: skip
VIEWPORT = {"width": 1400, "height": 1000}
IMAGE_TIMEOUT_MS = 120_000
"""Loading the thumbnails renders them (the first render of a server process compiles nothing, but
loads the bundle); generous for a busy 2-core machine."""
TINT_TOLERANCE = 10
"""A screenshot pixel counts as tinted when each channel is within this of the photo blended with it."""
COVERAGE = 0.8
"""At least this share of the masked pixels must show the tint in the overlay."""
INSIDE = 0.9
"""At least this share of the tinted pixels must lie inside the masks."""
TARGETS = {"dash-a": 0, "dash-b": 10, "dash-c": 20}
"""Extra target cameras of the batch: name -> index of the baseline camera used."""


@dataclass
class Dashboard:
    server: Server
    job_id: str
    reader: str
    """A read key of site 'lab' (which has versions 1 and 2 and the batch job)."""
    stranger: str
    """A read key of site 'other' (no versions)."""


def _raw_key(client: httpx.Client) -> str:
    return client.headers["Authorization"].split()[1]


@pytest.fixture(scope="module")
def dashboard(tmp_path_factory: pytest.TempPathFactory, synthetic_site: SyntheticSite) -> Iterator[Dashboard]:
    """One server: site 'lab' imported from the synthetic bundle plus one batch job run to the end;
    site 'other' empty."""
    root = tmp_path_factory.mktemp("dash")
    server = Server(root, f"sqlite:///{root / 'scar3d.db'}")
    server.start()
    try:
        with admin(server) as a:
            for name in ("lab", "other"):
                assert a.post("/v1/sites", json={"name": name, "description": "test"}).status_code == 201
        writer = _key(server, "lab", "write")
        answer = writer.post("/v1/sites/lab/baseline", files=_bundle_zip(synthetic_site))
        assert answer.status_code == 202, answer.text
        assert wait_job(writer, answer.json()["id"])["state"] == "succeeded"
        # Extra target cameras (baseline photos' cameras, in the site's frame): the page shows their masks.
        cameras = json.loads((Path(synthetic_site.bundle.root) / "cameras.json").read_text())  # type: ignore[attr-defined]
        entries = cameras if isinstance(cameras, list) else list(cameras.values())
        chosen = {name: entries[k] for name, k in TARGETS.items()}
        target = ("targets", ("t.json", json.dumps(chosen).encode(), "application/json"))
        answer = writer.post("/v1/sites/lab/batches", files=[*_files(synthetic_site.post_images), target])
        assert answer.status_code == 202, answer.text
        job = wait_job(writer, answer.json()["id"])
        assert job["state"] == "succeeded", job
        reader, stranger = _key(server, "lab", "read"), _key(server, "other", "read")
        yield Dashboard(server, str(job["id"]), _raw_key(reader), _raw_key(stranger))
    finally:
        server.stop()


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    if not os.access(CHROMIUM, os.X_OK):
        pytest.fail(f"the dashboard test needs Chromium at {CHROMIUM}: run `make browser` "
                    "(or set SCAR3D_TEST_CHROMIUM to a Chromium binary)")  # fmt: skip
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        chromium = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield chromium
        chromium.close()


def _context(browser: Any, dash: Dashboard) -> Any:
    return browser.new_context(base_url=dash.server.url, viewport=VIEWPORT, device_scale_factor=1)


def _login(browser: Any, dash: Dashboard, key: str) -> tuple[Any, Any]:
    """A browser context logged in with `key`, and its page (on the sites list)."""
    context = _context(browser, dash)
    page = context.new_page()
    page.goto("/")
    page.fill("input[name=key]", key)
    with page.expect_navigation() as nav:
        page.click("button[type=submit]")
    assert nav.value.status == 200 and page.url.rstrip("/") == dash.server.url
    return context, page


def _wait_images(page: Any, selector: str) -> list[dict[str, Any]]:
    """Scroll each image matched into view, wait until all have loaded; their boxes in page pixels."""
    for image in page.query_selector_all(selector):
        image.scroll_into_view_if_needed()
    page.wait_for_function(
        "s => [...document.querySelectorAll(s)].every(i => i.complete)",
        arg=selector,
        timeout=IMAGE_TIMEOUT_MS,
    )
    page.evaluate("window.scrollTo(0, 0)")
    return page.evaluate(  # type: ignore[no-any-return]
        """s => [...document.querySelectorAll(s)].map(i => { const r = i.getBoundingClientRect();
            return {cls: i.className, view: i.dataset.view || '', alt: i.alt,
                    natural: [i.naturalWidth, i.naturalHeight],
                    box: [r.left + window.scrollX, r.top + window.scrollY, r.width, r.height]}; })""",
        selector,
    )


def test_a_wrong_key_shows_the_login_form_again_with_401(browser: Any, dashboard: Dashboard) -> None:
    context = _context(browser, dashboard)
    page = context.new_page()
    first = page.goto("/")
    assert first is not None and first.status == 200 and page.query_selector("form.login")
    page.fill("input[name=key]", "s3d_000000000000_wrong")
    with page.expect_navigation() as nav:
        page.click("button[type=submit]")
    assert nav.value.status == 401
    assert page.query_selector("form.login input[name=key]") and "not valid" in page.inner_text("form.login")
    assert context.cookies() == []
    hidden = page.goto("/ui/sites/lab")  # a page without a session: the form, which comes back here
    assert hidden is not None and hidden.status == 401
    assert page.get_attribute("input[name=next]", "value") == "/ui/sites/lab"
    context.close()
    forged = httpx.post(f"{dashboard.server.url}/login", data={"key": dashboard.reader},
                        headers={"Origin": "http://elsewhere.example"})  # fmt: skip
    assert forged.status_code == 403 and "set-cookie" not in forged.headers  # a form from another site


def test_a_read_key_sees_its_site_versions_thumbnails_and_downloads(
    browser: Any, dashboard: Dashboard
) -> None:
    context, page = _login(browser, dashboard, dashboard.reader)
    [cookie] = context.cookies()
    assert cookie["httpOnly"] and cookie["sameSite"] == "Strict" and cookie["value"] == dashboard.reader
    assert dashboard.reader not in page.url
    assert [a.inner_text() for a in page.query_selector_all("main table a")] == ["lab"]  # not 'other'
    with page.expect_navigation():
        page.click("main table a >> text=lab")
    assert page.url.endswith("/ui/sites/lab")
    thumbs = _wait_images(page, "img.thumb")
    assert sorted(t["alt"] for t in thumbs) == ["version 1", "version 2"]
    assert all(t["natural"][0] == CONFIG.thumb_width and t["natural"][1] > 0 for t in thumbs), thumbs
    assert page.evaluate("[...document.querySelectorAll('img.thumb')].every(i => i.naturalWidth > 0)")
    versions = page.inner_text("table.versions")
    assert dashboard.job_id in versions
    jobs = page.evaluate("[...document.querySelectorAll('table.jobs tr')].slice(1).map(r => r.innerText)")
    assert [j.split("\t")[1:3] for j in jobs] == [["batch", "succeeded"], ["import", "succeeded"]], jobs
    assert all("100%" in j for j in jobs)

    href = page.get_attribute('a.download[data-file="scene.ply"]', "href")
    assert href == "/ui/sites/lab/versions/2/scene.ply"
    ours = context.request.get(href)
    with httpx.Client(base_url=dashboard.server.url, timeout=60) as api:
        theirs = api.get("/v1/sites/lab/versions/latest/scene.ply",
                         headers={"Authorization": f"Bearer {dashboard.reader}"})  # fmt: skip
    assert ours.status == 200 and theirs.status_code == 200 and ours.body() == theirs.content
    bundle = context.request.get("/ui/sites/lab/versions/2/bundle.zip")
    assert bundle.status == 200 and bundle.body()[:2] == b"PK"
    context.close()


def _tinted(shot: np.ndarray, photo: np.ndarray, rgb: tuple[int, int, int]) -> np.ndarray:
    """[H, W] bool: the pixel is the photo blended with `rgb` at the dashboard's tint weight and
    visibly differs from the photo."""
    alpha = CONFIG.overlay_alpha
    expected = (1 - alpha) * photo.astype(np.float32) + alpha * np.array(rgb, dtype=np.float32)
    close = np.abs(shot.astype(np.float32) - expected).max(axis=-1) <= TINT_TOLERANCE
    visible = np.abs(expected - photo).max(axis=-1) > 2 * TINT_TOLERANCE
    return close & visible  # type: ignore[no-any-return]


def _crop(screenshot: Image.Image, box: list[float]) -> np.ndarray:
    x, y, w, h = (round(v) for v in box)
    return np.array(screenshot.crop((x, y, x + w, y + h)).convert("RGB"))


def _check_tints(screenshot: Image.Image, folder: Path, under: str, plain_img: dict[str, Any],
                 overlay_img: dict[str, Any]) -> int:  # fmt: skip
    """Check one view's (or target's) pair of pictures in the screenshot against its downloaded
    masks in `folder`: the plain picture (`under`.png) shows no tint, the overlay tints the masks'
    pixels and little else. Returns how many of its masks had pixels to check."""
    base = np.array(Image.open(folder / f"{under}.png").convert("RGB"))
    checked = 0
    for kind, rgb in (("addition", ADDITION_RGB), ("removal", REMOVAL_RGB)):
        mask = np.array(Image.open(folder / f"{kind}.png")) > MASK_ON
        drawn = _tinted(_crop(screenshot, overlay_img["box"]), base, rgb)
        plain = _tinted(_crop(screenshot, plain_img["box"]), base, rgb)
        assert plain.sum() <= 0.01 * max(mask.sum(), 1), (folder.name, kind, f"the plain {under} is tinted")
        if mask.any():
            checked += 1
            assert drawn.mean() >= COVERAGE * mask.mean(), (folder.name, kind, drawn.mean(), mask.mean())
            assert (drawn & mask).sum() >= INSIDE * drawn.sum(), (folder.name, kind, "tint outside the mask")
    return checked


def test_a_finished_job_page_draws_the_overlays(browser: Any, dashboard: Dashboard, tmp_path: Path) -> None:
    with Client(dashboard.server.url, dashboard.reader) as client:
        result = client.result(dashboard.job_id)
        client.download_masks(dashboard.job_id, tmp_path / "masks")
    context, page = _login(browser, dashboard, dashboard.reader)
    page.goto("/ui/sites/lab")
    with page.expect_navigation():
        page.click(f"table.jobs >> text={dashboard.job_id}")
    assert page.url.endswith(f"/ui/jobs/{dashboard.job_id}")
    assert page.query_selector('meta[http-equiv="refresh"]') is None  # finished: no reloading
    images = _wait_images(page, "img.view")
    assert all(i["natural"][0] > 0 for i in images), images
    at_targets = _wait_images(page, "img.target")
    assert all(i["natural"][0] > 0 for i in at_targets), at_targets
    shot_path = tmp_path / "dashboard_job.png"
    page.screenshot(path=str(shot_path), full_page=True)
    cache = Path(os.environ.get("SCAR3D_TEST_CACHE", "/work/cache"))
    if cache.is_dir():
        shutil.copyfile(shot_path, cache / "dashboard_job.png")
    screenshot = Image.open(shot_path)
    assert result["objects"], "the batch (one inserted object) should give at least one change object"

    boxes = {(i["view"], i["cls"].split()[-1]): i for i in images}
    views = {Path(v["masks"]["change"]).parent.name for v in result["views"] if v.get("masks")}
    assert {kind for _, kind in boxes} == {"photo", "render", "overlay"} and {v for v, _ in boxes} == views
    checked = sum(
        _check_tints(
            screenshot, tmp_path / "masks" / view, "photo", boxes[view, "photo"], boxes[view, "overlay"]
        )
        for view in sorted(views)
    )
    assert checked > 0, "no view of the job has an addition or removal mask pixel"

    # The target cameras: the baseline render at each, and the render with its masks tinted.
    names = [t["name"] for t in result["targets"]]
    assert names == list(TARGETS)
    drawn_at = {(i["view"], i["cls"].split()[-1]): i for i in at_targets}
    assert set(drawn_at) == {(n, kind) for n in names for kind in ("render", "overlay")}, drawn_at
    folder = tmp_path / "masks" / "targets"
    checked = sum(
        _check_tints(screenshot, folder / n, "render", drawn_at[n, "render"], drawn_at[n, "overlay"])
        for n in names
    )
    assert checked > 0, "no target camera of the job has an addition or removal mask pixel"

    objects = page.query_selector_all("table.objects tr")[1:]
    assert len(objects) == len(result["objects"])
    labels = page.inner_text("table.objects")
    assert all(str(o["label"]) in labels for o in result["objects"])
    viewer = page.get_attribute("a.viewer", "href")
    assert viewer is not None and urlparse(viewer).netloc == "app.rerun.io"
    recording = parse_qs(urlparse(viewer).query)["url"][0]
    assert f"/v1/jobs/{dashboard.job_id}/recording.rrd?token=" in recording
    assert httpx.get(recording, timeout=60).status_code == 200  # the viewer opens it without a key
    assert (
        page.get_attribute('a.download[data-file="scene.ply"]', "href")
        == "/ui/sites/lab/versions/2/scene.ply"
    )
    context.close()


def test_a_key_of_another_site_gets_the_403_page(browser: Any, dashboard: Dashboard) -> None:
    context, page = _login(browser, dashboard, dashboard.stranger)
    assert [a.inner_text() for a in page.query_selector_all("main table a")] == ["other"]
    job = f"/ui/jobs/{dashboard.job_id}"
    lab = "/ui/sites/lab"
    for path in (lab, job, f"{lab}/versions/1/thumb.png", f"{lab}/versions/2/scene.ply",
                 f"{job}/views/x/overlay.png"):  # fmt: skip
        answer = page.goto(path)
        assert answer is not None and answer.status == 403, (path, answer and answer.status)
        assert "403" in page.inner_text("h1") and "Traceback" not in page.content()
    missing = page.goto("/ui/jobs/000000000000000000000000")
    assert missing is not None and missing.status == 404 and "404" in page.inner_text("h1")
    context.close()
    context, page = _login(browser, dashboard, dashboard.reader)
    answer = page.goto("/ui/sites/other")
    assert answer is not None and answer.status == 403
    context.close()
