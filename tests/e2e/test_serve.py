"""The live console's protocol, without a browser: a real server on a free port, real sockets."""

from __future__ import annotations

import json
import socket
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest

from websockets.exceptions import InvalidStatus  # the web extra is part of the test environment
from websockets.sync.client import connect

from chatmpc_core import serve
CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def console(tmp_path):
    started = []

    def start(config="navigation_env_a_regex.yaml", **kwargs):
        kwargs.setdefault("overrides", ["runtime.max_steps=400"])
        s = serve.start_in_thread(CONFIGS / config, port=free_port(), out=tmp_path / "rec", **kwargs)
        started.append(s)
        return s

    yield start
    for s in started:
        s.stop()


def ws_url(served, token=None):
    base = served.url.split("?")[0].replace("http://", "ws://") + "ws"
    return base + (f"?token={token}" if token else "")


def recv_until(ws, pred, timeout=10.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        msg = json.loads(ws.recv(timeout=max(0.01, deadline - time.monotonic())))
        if pred(msg):
            return msg
    raise AssertionError("no such message in time")


def replies(ws, n=1, timeout=10.0):
    out = []
    while len(out) < n:
        out.append(recv_until(ws, lambda m: m["type"] in ("error",) or (m["type"] == "chat" and m["entry"]["role"] == "reply"), timeout))
    return out


def test_token_is_required_for_http_and_websocket_and_origin_is_checked(console):
    served = console(token="s3cret-token")
    root = served.url.split("?")[0]
    with pytest.raises(urllib.error.HTTPError) as err:
        urllib.request.urlopen(root, timeout=5)
    assert err.value.code == 403 and "token" in err.value.read().decode()
    with pytest.raises(urllib.error.HTTPError):
        urllib.request.urlopen(root + "static/app.js?token=wrong", timeout=5)
    assert urllib.request.urlopen(served.url, timeout=5).status == 200
    with pytest.raises(InvalidStatus):
        connect(ws_url(served))
    with pytest.raises(InvalidStatus):
        connect(ws_url(served, "s3cret-token"), origin="http://evil.example")
    host = root.split("//")[1].rstrip("/")
    with connect(ws_url(served, "s3cret-token"), origin=f"http://{host}") as ws:
        assert json.loads(ws.recv(timeout=5))["type"] == "hello"


def test_a_non_loopback_host_gets_a_generated_token_in_its_url(tmp_path):
    served = serve.build(CONFIGS / "navigation_env_a_regex.yaml", host="0.0.0.0", port=free_port(),
                         out=tmp_path / "rec", overrides=["runtime.max_steps=5"])
    try:
        assert "?token=" in served.url and len(served.console.token) >= 24
    finally:
        served.manager.stop()


def test_bad_messages_get_error_replies_and_the_server_keeps_serving(console):
    served = console()
    with connect(ws_url(served)) as ws:
        hello = json.loads(ws.recv(timeout=5))
        theta0 = hello["theta_history"][-1]["theta"]
        for raw, code in [("{not json", "malformed"), ("[1, 2]", "malformed"),
                          ('{"type": "dance"}', "unknown_type"),
                          ('{"type": "control", "action": "explode"}', "bad_action"),
                          ('{"type": "speed", "factor": 99}', "bad_speed"),
                          (json.dumps({"type": "prompt", "text": "x" * 501}), "too_long")]:
            ws.send(raw)
            err = recv_until(ws, lambda m: m["type"] == "error")
            assert err["code"] == code, (raw, err)
        assert "500" in err["message"]
        ws.send(json.dumps({"type": "prompt", "text": "Separate from the vase."}))
        reply = replies(ws)[0]["entry"]
        assert reply["theta_before"] == theta0  # the long prompt changed nothing
        assert reply["intent"] == "away_from_vase" and reply["theta_after"]["vase"] < theta0["vase"]
        ws.send(json.dumps({"type": "prompt", "text": "undo"}))
        undone = replies(ws)[0]["entry"]
        assert undone["command"] == "undo" and undone["theta_after"] == theta0


def test_prompt_flood_is_rate_limited_with_a_message(console):
    served = console(prompt_limit=3, prompt_window_s=60)
    with connect(ws_url(served)) as ws:
        ws.recv(timeout=5)
        for _ in range(4):
            ws.send(json.dumps({"type": "prompt", "text": "sing me a song"}))
        err = recv_until(ws, lambda m: m["type"] == "error")
        assert err["code"] == "rate_limited" and "at most 3" in err["message"]


def test_two_clients_see_the_same_state_and_a_reconnecting_one_catches_up(console):
    served = console()
    with connect(ws_url(served)) as a, connect(ws_url(served)) as b:
        a.recv(timeout=5), b.recv(timeout=5)
        a.send(json.dumps({"type": "prompt", "text": "Separate from the vase."}))
        ra, rb = replies(a)[0]["entry"], replies(b)[0]["entry"]
        assert ra == rb and ra["prompt"] == "Separate from the vase."
        b.send(json.dumps({"type": "control", "action": "start"}))
        fa = recv_until(a, lambda m: m["type"] == "state" and m["frame"] and m["frame"]["step"] >= 3)
        fb = recv_until(b, lambda m: m["type"] == "state" and m["frame"] and m["frame"]["step"] >= fa["frame"]["step"])
        assert fb["frame"]["trial"] == fa["frame"]["trial"] == 1
    time.sleep(0.3)
    with connect(ws_url(served)) as c:
        hello = json.loads(c.recv(timeout=5))
        said = [e.get("text") or e.get("prompt") for e in hello["chat"]]
        assert "Separate from the vase." in said and len(hello["chat"]) == 2
        assert hello["theta_history"][-1]["theta"] == ra["theta_after"] and len(hello["theta_history"]) == 2
        assert hello["trails"] and len(hello["trails"][-1]["points"]) >= 3
        assert hello["frame"]["trial"] == 1


def test_stopping_the_server_completes_the_record(console, tmp_path):
    served = console()
    with connect(ws_url(served)) as ws:
        ws.recv(timeout=5)
        ws.send(json.dumps({"type": "prompt", "text": "Separate from the vase."}))
        replies(ws)
        ws.send(json.dumps({"type": "control", "action": "start"}))
        recv_until(ws, lambda m: m["type"] == "state" and m["frame"] and m["frame"]["step"] >= 2)
    served.stop()
    rec = tmp_path / "rec"
    summary = json.loads((rec / "summary.json").read_text())
    assert summary["trials"], summary
    events = [json.loads(line) for line in (rec / "events.jsonl").read_text().splitlines()]
    assert any(e.get("prompt") == "Separate from the vase." for e in events)
    assert (rec / "figures" / "trajectories.png").is_file()
    assert (rec / "config.yaml").is_file()


def test_switching_config_ends_the_record_and_starts_a_new_one(console, tmp_path):
    served = console()
    assert {"navigation_env_a_regex", "navigation_env_b_regex", "driving_case1"} <= {c["id"] for c in served.manager.configs}
    with connect(ws_url(served)) as ws:
        ws.recv(timeout=5)
        ws.send(json.dumps({"type": "switch", "config": "../secret"}))
        assert recv_until(ws, lambda m: m["type"] == "error")["code"] == "bad_config"
        ws.send(json.dumps({"type": "control", "action": "start"}))
        recv_until(ws, lambda m: m["type"] == "state" and m["frame"] and m["frame"]["step"] >= 2)
        ws.send(json.dumps({"type": "switch", "config": "navigation_env_b_regex"}))  # during the trial
        hello = recv_until(ws, lambda m: m["type"] == "hello", timeout=60)
        assert hello["config"] == "navigation_env_b_regex" and hello["record"].endswith("rec-2")
        assert hello["scene"]["name"] == "navigation_env_b_regex" and not hello["chat"] and not hello["trails"]
    first = json.loads((tmp_path / "rec" / "summary.json").read_text())
    assert first["complete"] and first["trials"][0]["steps"] >= 2


def test_the_page_and_its_assets_ship_inside_the_package():
    import re
    from importlib.resources import files

    static = files("chatmpc_core.serve") / "static"
    html = (static / "index.html").read_text(encoding="utf-8")
    refs = re.findall(r'(?:src|href)="([^"]+)"', html)
    assert refs and all(r.startswith("static/") and (static / r[len("static/"):]).is_file() for r in refs)
    for name in ("index.html", "app.js", "style.css"):
        assert not re.search(r"https?://", (static / name).read_text(encoding="utf-8")), name
    js = (static / "app.js").read_text(encoding="utf-8")
    assert "textContent" in js and "innerHTML" not in js and "insertAdjacentHTML" not in js


def test_a_built_wheel_ships_the_page(tmp_path):
    import subprocess
    import sys
    import zipfile

    root = Path(__file__).resolve().parents[2]
    result = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                             "-q", str(root), "-w", str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    names = zipfile.ZipFile(next(tmp_path.glob("chatmpc-*.whl"))).namelist()
    for asset in ("index.html", "app.js", "style.css"):
        assert f"chatmpc_core/serve/static/{asset}" in names


def test_a_page_that_stops_reading_never_blocks_the_sender():
    import asyncio

    from chatmpc_core.serve.hub import Client

    async def go():
        client = Client(websocket=None, limit=4)
        for i in range(100):
            client.push(str(i))  # returns at once even though nothing drains the queue
        return client

    client = asyncio.run(go())
    assert client.lagging and client.queue.qsize() == 4


@pytest.mark.parametrize("signame", ["SIGTERM", "SIGINT"])
def test_a_signal_to_chatmpc_serve_completes_the_record_and_exits_130(tmp_path, signame):
    import signal
    import subprocess
    import sys

    port, out = free_port(), tmp_path / "rec"
    proc = subprocess.Popen(
        [sys.executable, "-m", "chatmpc_core.cli.app", "serve", str(CONFIGS / "navigation_env_a_regex.yaml"),
         "--port", str(port), "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=CONFIGS.parent,
    )
    try:
        line = proc.stdout.readline()
        assert f"http://127.0.0.1:{port}/" in line, (line, proc.stderr.read() if proc.poll() is not None else "")
        deadline = time.monotonic() + 30
        while True:
            try:
                ws = connect(f"ws://127.0.0.1:{port}/ws")
                break
            except OSError:
                assert time.monotonic() < deadline, "the server did not listen"
                time.sleep(0.1)
        with ws:
            ws.recv(timeout=10)
            ws.send(json.dumps({"type": "control", "action": "start"}))
            recv_until(ws, lambda m: m["type"] == "state" and m["frame"] and m["frame"]["step"] >= 3)
            proc.send_signal(getattr(signal, signame))
        status = proc.wait(timeout=60)
    finally:
        proc.kill()
    # The parent sees the status the README promises, not death by the signal (-15).
    assert status == 130, (status, proc.stderr.read())
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] and summary["trials"] and summary["trials"][0]["steps"] >= 3
    assert (out / "figures" / "trajectories.png").is_file()


def test_serve_on_a_busy_port_is_bad_input_and_writes_nothing(chatmpc, tmp_path):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        result = chatmpc("serve", CONFIGS / "navigation_env_a_regex.yaml", "--port", port, "--out", tmp_path / "rec")
    assert result.returncode == 2 and f"--port {port}: cannot listen there" in result.stderr
    assert "Traceback" not in result.stderr and not (tmp_path / "rec").exists()
