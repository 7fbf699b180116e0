"""The live console in a real headless Chromium, driven through Selenium.

Needs Debian's ``chromium`` and ``chromium-driver`` (CI installs them); without them these tests
fail with a message saying so, never skip. They use the regex configs so that the browser, not
the sentence encoder's loading, is what they time.
"""

from __future__ import annotations

import base64
import os
import shutil
import socket
import tempfile
import time
from pathlib import Path

import pytest

from chatmpc_core import serve
ROOT = Path(__file__).resolve().parents[2]
CONFIGS = ROOT / "configs"
# Screenshots go to CHATMPC_SCREENSHOTS (set it to docs/images to refresh the README's), else to
# a temporary folder: a test run never writes into the checkout.
_SHOTS = Path(os.environ.get("CHATMPC_SCREENSHOTS") or tempfile.mkdtemp(prefix="chatmpc-shots-"))
SCREENSHOT = _SHOTS / "console.png"
SCREENSHOT_DRIVING = _SHOTS / "console_driving.png"
CHROMIUM = os.environ.get("CHATMPC_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
CHROMEDRIVER = os.environ.get("CHATMPC_CHROMEDRIVER") or shutil.which("chromedriver") or "/usr/bin/chromedriver"

# A stand-in for the browser's speech recognition: start() "hears" window.__spoken.
FAKE_SPEECH = """
window.__spoken = "";
window.SpeechRecognition = class {
  start() { setTimeout(() => {
    const alt = [{ transcript: window.__spoken, confidence: 0.9 }];
    if (this.onresult) this.onresult({ results: [alt] });
    if (this.onend) this.onend();
  }, 30); }
  stop() { if (this.onend) this.onend(); }
};
"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def browser(tmp_path):
    missing = [p for p in (CHROMIUM, CHROMEDRIVER) if not Path(p).is_file()]
    if missing:
        pytest.fail(f"the browser tests need Chromium and its driver; missing {', '.join(missing)} "
                    "(Debian: apt-get install -y chromium chromium-driver)", pytrace=False)
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for flag in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--disable-dev-shm-usage", "--window-size=1500,900", "--hide-scrollbars",
                 f"--user-data-dir={tmp_path / 'chromium-profile'}"):
        opts.add_argument(flag)
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)
    driver.set_window_size(1500, 900)
    driver.execute_cdp_cmd("Page.addScriptToEvaluateOnNewDocument", {"source": FAKE_SPEECH})
    yield driver
    driver.quit()


def wait(driver, js, timeout=20.0, what=""):
    """Poll ``js`` until it is truthy. A script error (the page's script not run yet, a page
    still loading) counts as "not yet"; on timeout the message says what the browser shows."""
    from selenium.common.exceptions import JavascriptException

    deadline = time.monotonic() + timeout
    error = ""
    while time.monotonic() < deadline:
        try:
            value = driver.execute_script("return " + js)
        except JavascriptException as exc:
            value, error = None, exc.msg
        if value:
            return value
        time.sleep(0.05)
    shown = driver.execute_script("return [location.href, document.readyState, document.title]")
    raise AssertionError(f"timed out waiting for {what or js}; the page: {shown}"
                         + (f"; last script error: {error}" if error else ""))


def say(driver, text):
    from selenium.webdriver.common.by import By

    box = driver.find_element(By.ID, "prompt")
    box.send_keys(text)
    driver.find_element(By.ID, "send").click()


def last_reply(driver, prompt, timeout=20.0):
    return wait(driver, f"""(() => {{ const r = [...window.chatmpc.chat.values()].filter(
        e => e.role === 'reply' && e.prompt === {prompt!r}); return r.length ? r[r.length - 1] : null; }})()""",
                timeout, f"the reply to {prompt!r}")


def canvas(driver):
    return base64.b64decode(driver.execute_script(
        "return document.getElementById('scene').toDataURL('image/png').split(',')[1]"))


def click(driver, element_id):
    from selenium.webdriver.common.by import By

    driver.find_element(By.ID, element_id).click()


def test_navigation_env_a_in_chromium(browser, tmp_path, monkeypatch):
    from selenium.common.exceptions import NoAlertPresentException
    from selenium.webdriver.common.by import By

    monkeypatch.chdir(tmp_path)  # the record goes to runs/..., as the page shows it
    served = serve.start_in_thread(CONFIGS / "navigation_env_a_regex.yaml", port=free_port(),
                                   out=Path("runs") / "navigation_env_a")
    try:
        browser.get(served.url)
        wait(browser, "window.chatmpc?.scene && window.chatmpc.ws?.readyState === 1", what="the page to connect")
        assert browser.find_element(By.ID, "mic").is_displayed()  # the stand-in recognition is there
        chips = browser.find_elements(By.CSS_SELECTOR, "#chips .chip")
        assert len(chips) >= 4 and "vase" in " ".join(c.text for c in chips)
        # Trial 1 at ×4, then the paper's prompt between trials.
        browser.execute_script("document.getElementById('speed').value = '4';"
                               "document.getElementById('speed').dispatchEvent(new Event('change'))")
        click(browser, "btn-start")
        wait(browser, "window.chatmpc.trials.length >= 1", 30, "trial 1 to end")
        say(browser, "Separate from the vase.")
        reply = last_reply(browser, "Separate from the vase.")
        assert reply["intent"] == "away_from_vase" and reply["theta_after"]["vase"] == pytest.approx(0.2)
        chat = browser.find_element(By.ID, "chat").text
        assert "θ_vase 0.40 → 0.20" in chat and "away_from_vase" in chat
        assert "0.20" in browser.find_element(By.ID, "theta-table").text
        # Trial 2: the scene moves between two frames.
        browser.execute_script("document.getElementById('speed').value = '1';"
                               "document.getElementById('speed').dispatchEvent(new Event('change'))")
        click(browser, "btn-next")
        wait(browser, "window.chatmpc.frame && window.chatmpc.frame.trial === 2 && window.chatmpc.frame.step >= 2", 20)
        first, step = canvas(browser), browser.execute_script("return window.chatmpc.frame.step")
        # One control step takes Δt = 0.2 s here: compare frames a step apart (and a draw later).
        wait(browser, f"window.chatmpc.frame.step > {step}", 5, "the next control step")
        time.sleep(0.1)
        assert canvas(browser) != first, "the scene did not change between two frames"
        # Mid-way through trial 2, paused: the picture in the README.
        wait(browser, "window.chatmpc.frame.step >= 11", 20)
        click(browser, "btn-pause")
        wait(browser, "window.chatmpc.status.paused", 5)
        time.sleep(0.1)
        SCREENSHOT.parent.mkdir(parents=True, exist_ok=True)
        browser.save_screenshot(str(SCREENSHOT))
        assert SCREENSHOT.stat().st_size > 20_000
        click(browser, "btn-resume")
        # Markup in a prompt is shown as text, never run.
        attack = "<img src=x onerror=alert(1)>"
        say(browser, attack)
        last_reply(browser, attack)
        users = [li.text for li in browser.find_elements(By.CSS_SELECTOR, "#chat li.user .text")]
        assert attack in users
        assert not browser.find_elements(By.CSS_SELECTOR, "#chat img")
        with pytest.raises(NoAlertPresentException):
            browser.switch_to.alert.text
        not_understood = browser.find_elements(By.CSS_SELECTOR, "#chat li.not-understood")
        assert not_understood and len(not_understood[-1].find_elements(By.CSS_SELECTOR, ".examples li")) >= 2
        # A "spoken" sentence arrives as a prompt.
        browser.execute_script("window.__spoken = 'You do not have to be so careful about the toy.'")
        click(browser, "mic")
        spoken = last_reply(browser, "You do not have to be so careful about the toy.")
        assert spoken["intent"] == "closer_to_toy"
        assert "spoken" in browser.find_element(By.ID, "chat").text
        browser.execute_script("document.getElementById('speed').value = '4';"
                               "document.getElementById('speed').dispatchEvent(new Event('change'))")
        wait(browser, "window.chatmpc.trials.length >= 2", 30, "trial 2 to end")
        t1, t2 = browser.execute_script("return window.chatmpc.trials")[:2]
        assert t2["min_clearance"]["vase"] > t1["min_clearance"]["vase"]
    finally:
        served.stop()


def test_driving_case1_report_during_the_drive(browser, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    served = serve.start_in_thread(CONFIGS / "driving_case1_regex.yaml", port=free_port(),
                                   out=Path("runs") / "driving_case1")
    try:
        browser.get(served.url)
        wait(browser, "window.chatmpc?.scene && window.chatmpc.ws?.readyState === 1", what="the page to connect")
        scene = browser.execute_script("return window.chatmpc.scene")
        assert scene["invert_y"] and scene["dt"] == 0.04
        unseen = next(o for o in scene["obstacles"] if not o["recognized"])
        click(browser, "btn-start")
        # Real time (Δt = 0.04 s): the car drives down the map towards the unseen obstacle.
        dist = f"Math.hypot(window.chatmpc.frame.position[0] - {unseen['center'][0]}, window.chatmpc.frame.position[1] - {unseen['center'][1]})"
        wait(browser, f"window.chatmpc.frame && {dist} < 27", 40, "the car to approach")
        first = canvas(browser)
        say(browser, "obstacle on the right front!")
        reply = last_reply(browser, "obstacle on the right front!")
        at = browser.execute_script(f"return {dist}")
        assert reply["step"] is not None and reply["theta_after"]["right_front"] > reply["theta_before"]["right_front"]
        assert "θ_right_front 0.00 → 1.00" in browser.find_element("id", "chat").text
        names = sorted(o["name"] for o in scene["obstacles"])
        wait(browser, f"window.chatmpc.frame.obstacles.some(o => !{names!r}.includes(o.name))", 5,
             "the reported (virtual) obstacle to appear")
        assert canvas(browser) != first
        wait(browser, f"{dist} < 16", 10)
        browser.save_screenshot(str(SCREENSHOT_DRIVING))
        # The car swerves: once past the obstacle, its path never came within the obstacle's radius.
        wait(browser, f"window.chatmpc.frame.position[1] < {unseen['center'][1] - 8}", 30, "the car to pass the obstacle")
        closest = browser.execute_script(f"""return Math.min(...window.chatmpc.trails[window.chatmpc.trails.length - 1]
            .points.map(p => Math.hypot(p[0] - {unseen['center'][0]}, p[1] - {unseen['center'][1]})))""")
        assert closest > unseen["radius"], (f"the car came {closest:.2f} m from the obstacle's centre; the report "
                                            f"applied at step {reply['step']} (about {at:.1f} m away when shown)")
    finally:
        served.stop()
