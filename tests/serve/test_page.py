"""The page of `rfdnet serve` in headless Chromium (Debian's chromium and chromium-driver), driven by
Selenium as a user would: pick the demo room's PLY, run, wait for the result, check the table and
that WebGL drew. RFDNET_SERVE_SCREENSHOT=path saves the screenshot there (the README's image:
`RFDNET_SERVE_SCREENSHOT=docs/images/serve.png make test`)."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import httpx
import pytest
import trimesh

from tests.serve.conftest import demo_room

webdriver = pytest.importorskip("selenium.webdriver")
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
DRIVER = shutil.which("chromedriver")
pytestmark = pytest.mark.skipif(CHROMIUM is None or DRIVER is None,
                                reason="no chromium / chromedriver (Debian: apt-get install -y chromium chromium-driver)")


@pytest.fixture
def browser(tmp_path):
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for flag in ("--headless=new", "--no-sandbox", "--enable-unsafe-swiftshader", "--use-angle=swiftshader",
                 "--window-size=1400,950", "--disable-background-networking", "--disable-component-update",
                 "--no-first-run", f"--user-data-dir={tmp_path / 'profile'}"):
        options.add_argument(flag)
    driver = webdriver.Chrome(options=options, service=Service(DRIVER))
    yield driver
    driver.quit()


def wait_for_state(driver, states: tuple[str, ...], timeout: float) -> str:
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    status = driver.find_element(By.ID, "status")
    WebDriverWait(driver, timeout, poll_frequency=0.25).until(lambda _: status.get_attribute("data-state") in states)
    return status.get_attribute("data-state")


def test_upload_the_demo_room_and_see_its_objects(server, browser, tmp_path):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import Select

    scan = tmp_path / "demo-room.ply"
    scan.write_bytes(trimesh.PointCloud(demo_room()).export(file_type="ply"))
    browser.get(server.url + "/")
    assert wait_for_state(browser, ("idle",), 10) == "idle"
    browser.find_element(By.ID, "file").send_keys(str(scan))
    Select(browser.find_element(By.NAME, "resolution")).select_by_value("32")
    error = browser.find_element(By.NAME, "mesh_error_mm")
    error.clear()
    error.send_keys("0")  # full meshes: simplifying them would only cost the test time
    # Another client's room first: the page shows its place in the queue, then its stage.
    httpx.post(server.url + "/api/jobs", data={"demo": "1", "resolution": "32", "full_meshes": "1"})
    browser.find_element(By.ID, "run").click()
    assert wait_for_state(browser, ("queued",), 30) == "queued"
    status = browser.find_element(By.ID, "status")
    assert "place 1" in status.text
    assert wait_for_state(browser, ("running", "done"), 120) in ("running", "done")
    state = wait_for_state(browser, ("done", "error"), 240)
    assert state == "done", status.text
    rows = browser.find_elements(By.CSS_SELECTOR, "#objects tbody tr")
    assert len(rows) == int(status.get_attribute("data-objects")) >= 3
    assert status.get_attribute("data-webgl") == "yes"
    assert browser.find_elements(By.CSS_SELECTOR, "#view canvas")
    links = [a.text for a in browser.find_elements(By.CSS_SELECTOR, "#downloads a")]
    assert {"detections.json", "scene.glb", "meshes.zip"} <= set(links)

    # Hiding an object hides its mesh and box traces and nothing else.
    rows[0].find_element(By.TAG_NAME, "input").click()
    hidden = browser.execute_script(
        "return document.getElementById('view').data.filter((t) => t.visible === false).map((t) => t.meta)")
    assert hidden and all(meta == [0] for meta in hidden)

    browser.save_screenshot(str(tmp_path / "serve.png"))
    target = os.environ.get("RFDNET_SERVE_SCREENSHOT")
    if target:
        rows[0].find_element(By.TAG_NAME, "input").click()  # everything shown again
        Path(target).parent.mkdir(parents=True, exist_ok=True)
        browser.save_screenshot(target)


def test_a_bad_file_gets_its_message_on_the_page(server, browser, tmp_path):
    from selenium.webdriver.common.by import By

    scan = tmp_path / "broken.ply"
    scan.write_bytes(b"this is not a ply file")
    browser.get(server.url + "/")
    browser.find_element(By.ID, "file").send_keys(str(scan))
    browser.find_element(By.ID, "run").click()
    assert wait_for_state(browser, ("done", "error"), 60) == "error"
    message = browser.find_element(By.ID, "message").text
    assert "broken.ply: not a PLY file" in message
    assert browser.find_element(By.ID, "run").is_enabled()  # the user can try again
