"""The console driven by a real browser (Debian's Chromium, headless, through Playwright): the
pages load without script errors, the 3D view renders, feedback posted from the page and
through the API appears in the statistics, the API key guards posting, and a cell is
commissioned from an uploaded scene. With GRASPD_SCREENSHOTS=DIR each page is saved there
(docs/img holds the README's)."""

from __future__ import annotations

import os
import shutil
import time
from pathlib import Path
from urllib.parse import quote

import httpx
import numpy as np
import pytest
from PIL import Image

from service.api.schemas import DetectOptions
from service.client import GraspdClient, load_request

pytestmark = pytest.mark.slow
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
SCREENSHOTS = os.environ.get("GRASPD_SCREENSHOTS")
VIEWPORT = {"width": 1400, "height": 1000}
OUTCOMES = ["picked", "dropped", "missed", "collision", "not_attempted"]


@pytest.fixture(scope="module")
def browser():
    if CHROMIUM is None:
        if os.environ.get("CI"):
            pytest.fail("chromium not installed (apt-get install chromium)")
        pytest.skip("chromium not installed")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        launched = playwright.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        yield launched
        launched.close()


@pytest.fixture()
def page(browser):
    opened = browser.new_page(viewport=VIEWPORT)
    opened.errors = []
    opened.on("pageerror", lambda error: opened.errors.append(str(error)))
    yield opened
    opened.close()


def _url(servers) -> str:
    return f"http://127.0.0.1:{servers.http_port}"


def _shot(page, name: str) -> None:
    if SCREENSHOTS:
        Path(SCREENSHOTS).mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(Path(SCREENSHOTS) / f"console-{name}.png"), full_page=True)


def test_the_pages_load_and_the_3d_view_renders(start_servers, sample_scene, page, tmp_path):
    servers = start_servers(warmup=False, record_images=True)
    rng = np.random.default_rng(0)
    with GraspdClient(_url(servers)) as client:
        for _ in range(3):
            answer = client.detect(load_request(sample_scene, DetectOptions()))
            for grasp in answer.grasps:
                outcome = rng.choice(OUTCOMES, p=[0.7, 0.1, 0.1, 0.05, 0.05])
                client.feedback(answer.request_id, grasp.rank, str(outcome))
    page.goto(f"{_url(servers)}/console")
    card = page.locator(".card", has_text="requests naming no cell")
    assert card.count() == 1
    assert page.evaluate("document.querySelector('.thumb').complete") is True
    _shot(page, "cells")
    card.locator("a[href*='/requests/']").click()
    page.wait_for_selector("#cloud[data-ready='1']", timeout=30_000)
    page.wait_for_timeout(500)  # WebGL draws after the promise
    assert page.title().startswith(f"Request {answer.request_id}")
    for image in ("#picture", "#depth"):
        assert page.evaluate(f"document.querySelector('{image}').naturalWidth") == 640
    assert page.locator("#grasps tr[data-rank]").count() == len(answer.grasps)
    page.locator("#cloud").screenshot(path=str(tmp_path / "cloud.png"))
    pixels = np.asarray(Image.open(tmp_path / "cloud.png").convert("RGB")).reshape(-1, 3)
    colours = np.unique(pixels // 16, axis=0)
    not_white = (pixels.min(axis=1) < 200).mean()
    assert len(colours) > 40 and not_white > 0.02, (len(colours), not_white)
    _shot(page, "request")
    page.goto(f"{_url(servers)}/console/cells/-")
    page.wait_for_selector("#failures-chart .main-svg")
    assert page.locator("#failures-chart .point").count() == len(OUTCOMES)  # a bar each
    assert page.locator("#success-chart .point").count() == 1  # one hour of picks
    assert page.locator("#recent tr").count() == 1 + 3
    _shot(page, "cell")
    page.goto(f"{_url(servers)}/console/commission")
    _shot(page, "commission")
    assert page.errors == []


def test_feedback_from_the_page_and_the_api_is_in_the_statistics(start_servers, sample_scene, page):
    servers = start_servers(warmup=False, api_key="s3cret")
    odd_id = "cycle 7 <b>'s\" & more"  # a PLC's own id: quoted in links, escaped in pages
    with GraspdClient(_url(servers), api_key="s3cret") as client:
        request = load_request(sample_scene, DetectOptions(top_k=2), request_id=odd_id)
        answer = client.detect(request)
        client.feedback(answer.request_id, 2, "picked")
    page.goto(f"{_url(servers)}/console/requests/{quote(odd_id, safe='')}")
    assert page.title() == f"Request {odd_id} · graspd console"
    page.wait_for_selector("#cloud[data-ready='1']", timeout=30_000)
    row = page.locator("#grasps tr[data-rank='1']")
    rate = answer.grasps[0].pick_rate.rate  # the shipped cards carry pick calibrations
    assert row.locator("td").nth(3).text_content() == f"{rate * 100:.0f} %"
    row.locator("select").select_option("dropped")
    row.locator("button").click()
    page.wait_for_selector("#feedback-status[data-result='refused']")
    assert "unauthenticated" in page.locator("#feedback-status").text_content()
    page.fill("#api-key", "s3cret")
    page.locator("#api-key").dispatch_event("change")
    row.locator("button").click()
    page.wait_for_selector("#feedback-status[data-result='ok']")
    assert row.locator(".reported").text_content() == "dropped"
    page.goto(f"{_url(servers)}/console/stats")
    reports = [int(t) for t in page.locator("table.stats td.reports").all_text_contents()]
    picked = [int(t) for t in page.locator("table.stats td.picked").all_text_contents()]
    assert sum(reports) == 2 and sum(picked) == 1
    checks = " ".join(page.locator("table.stats td.pick-rates").all_text_contents())
    assert checks.count("expected") == len({g.end_effector for g in answer.grasps[:2]}), checks
    _shot(page, "stats")
    assert page.errors == []


def test_a_cell_is_commissioned_from_an_uploaded_scene(start_servers, sample_scene, page, tmp_path):
    cells = tmp_path / "cells"
    cells.mkdir()
    servers = start_servers(warmup=False, cells=cells)
    page.goto(f"{_url(servers)}/console/commission")
    files = [f for f in sample_scene.iterdir() if f.suffix in (".json", ".png", ".npy")]
    page.set_input_files("#scene-files", [str(f) for f in files])
    page.click("#commission-form button[type=submit]")
    page.wait_for_selector("#fit-result:not([hidden])", timeout=60_000)
    assert "confidence" in page.locator("#commission-status").text_content()
    assert page.evaluate("document.getElementById('fit-picture').naturalWidth") == 640
    _shot(page, "commission-fit")
    page.fill("#cell-name", "line-9")
    page.click("#fit-result button")
    page.wait_for_selector("#save-status[data-result='ok']")
    assert (cells / "line-9.json").is_file()
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:
        listed = httpx.get(f"{_url(servers)}/v1/cells").json()["cells"]
        if any(c["name"] == "line-9" and c["loaded"] for c in listed):
            break
        time.sleep(0.2)
    else:
        pytest.fail(f"the saved cell is not served: {listed}")
    page.click("#fit-result button")  # saving again without overwrite is refused
    page.wait_for_selector("#save-status[data-result='refused']")
    assert "exists" in page.locator("#save-status").text_content()
    assert page.errors == []
