"""``chatmpc serve configs/highway_case1.yaml`` in a real headless Chromium: highway-env's own
frames appear beside the schematic scene, and a report during the drive still works.

Needs Debian's ``chromium`` and ``chromium-driver`` (CI installs them); without them the test
fails saying so. The screenshot goes to CHATMPC_SCREENSHOTS/console_highway.png
(``CHATMPC_SCREENSHOTS=docs/images`` refreshes the README's), else to a temporary folder.
"""

from __future__ import annotations

import base64
from pathlib import Path

from test_serve_browser import _SHOTS, CONFIGS, browser, click, free_port, last_reply, wait  # noqa: F401

from chatmpc_core import serve

SCREENSHOT_HIGHWAY = _SHOTS.absolute() / "console_highway.png"  # before the test changes folder


def test_highway_frames_in_chromium(browser, tmp_path, monkeypatch):  # noqa: F811
    monkeypatch.chdir(tmp_path)
    served = serve.start_in_thread(CONFIGS / "highway_case1.yaml", port=free_port(),
                                   out=Path("runs") / "highway_case1")
    try:
        browser.get(served.url)
        wait(browser, "window.chatmpc?.scene && window.chatmpc.ws?.readyState === 1", 60, "the page to connect")
        scene = browser.execute_script("return window.chatmpc.scene")
        assert scene["plant"] == "gymnasium" and scene["car"] and scene["invert_y"]
        assert browser.execute_script("return document.getElementById('sim-panel').hidden")  # no frame yet
        unseen = next(o for o in scene["obstacles"] if not o["recognized"])
        click(browser, "btn-start")
        # highway-env's frame arrives as a data URL and is decoded by the browser.
        wait(browser, "window.chatmpc.images > 2 && document.getElementById('sim-frame').naturalWidth > 0",
             30, "the simulator's frames")
        img = browser.execute_script("""const i = document.getElementById('sim-frame');
            return {w: i.naturalWidth, h: i.naturalHeight, src: i.src.slice(0, 23),
                    shown: !document.getElementById('sim-panel').hidden && i.getBoundingClientRect().width > 300}""")
        assert img == {"w": 720, "h": 200, "src": "data:image/jpeg;base64,", "shown": True}
        first = browser.execute_script("return document.getElementById('sim-frame').src")
        # The frames move with the car (a new picture several times a second).
        wait(browser, f"document.getElementById('sim-frame').src !== {first!r}", 5, "a new frame")
        pixels = base64.b64decode(first.split(",", 1)[1])
        assert len(pixels) > 2000  # a real picture of the road, not an empty surface
        dist = (f"Math.hypot(window.chatmpc.frame.position[0] - {unseen['center'][0]}, "
                f"window.chatmpc.frame.position[1] - {unseen['center'][1]})")
        # Half speed, and the prompt typed and sent in one go, so that a loaded machine's slow
        # browser still reports in time (the loop runs in real time and does not wait).
        browser.execute_script("""const s = document.getElementById('speed'); s.value = '0.5';
            s.dispatchEvent(new Event('change'));""")
        wait(browser, "window.chatmpc.status.speed === 0.5", 10, "half speed")
        wait(browser, f"window.chatmpc.frame && {dist} < 18", 60, "the car to approach the unseen car")
        browser.execute_script("""document.getElementById('prompt').value = arguments[0];
            document.getElementById('send').click();""", "there is an obstacle on the right front!")
        reply = last_reply(browser, "there is an obstacle on the right front!", 30)
        assert reply["theta_after"]["right_front"] == 1.0
        wait(browser, f"window.chatmpc.frame.position[0] > {unseen['center'][0] - 3}", 30, "the car to come alongside")
        SCREENSHOT_HIGHWAY.parent.mkdir(parents=True, exist_ok=True)
        assert browser.save_screenshot(str(SCREENSHOT_HIGHWAY))
        caption = browser.find_element("id", "sim-caption").text
        assert caption.startswith("simulator (gymnasium) · trial 1 · step "), caption
        # Past the missed car without a crash: highway-env's own flag would have ended the
        # episode and stopped the car where it hit.
        wait(browser, f"window.chatmpc.frame.position[0] > {unseen['center'][0] + 15}", 30, "the car to pass")
        # End the trial here: the trials table shows what highway-env says of each obstacle.
        click(browser, "btn-next")
        wait(browser, "window.chatmpc.trials.length === 1", 20, "the trial's end")
        assert browser.find_element("id", "th-objects").is_displayed()
        row = browser.find_element("css selector", "#trials tbody tr").text
        assert "recognized untouched, unrecognized untouched" in row and "none" in row, row
    finally:
        served.stop()
