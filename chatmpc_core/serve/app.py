"""The live console's web server: FastAPI (HTTP + one WebSocket) on uvicorn.

Protocol (JSON text frames). Client → server:
    {"type": "prompt", "text": "..."}
    {"type": "control", "action": "start|pause|resume|next_trial|restart_trial|stop"}
    {"type": "speed", "factor": 0.25..4}
    {"type": "switch", "config": "<sibling config id>"}
Server → client: ``hello`` (the whole state, on connect and after a switch), ``state`` (~25 Hz:
latest frame, new trail points, control status, step rate), ``chat``, ``theta``, ``trial_start``,
``trial_end``, ``run_state``, ``event``, ``image`` (the simulator's latest frame as a data URL,
a few times a second, where the plant renders), ``error`` (a bad message; the connection stays
open), ``reload`` (a new session: ask for ``hello`` again).
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import hmac
import json
import time
from importlib.resources import files
from pathlib import Path
from urllib.parse import urlsplit

from fastapi import FastAPI, Request, WebSocket, WebSocketDisconnect
from fastapi.responses import JSONResponse, PlainTextResponse, Response

from chatmpc_core.serve.hub import Client, Hub

MAX_PROMPT = 500
BROADCAST_HZ = 25.0
ACTIONS = ("start", "pause", "resume", "next_trial", "restart_trial", "stop")
STATIC = files("chatmpc_core.serve") / "static"
LOOPBACK = {"127.0.0.1", "localhost", "::1", "[::1]"}
TYPES = {".html": "text/html", ".js": "text/javascript", ".css": "text/css", ".svg": "image/svg+xml"}


class Console:
    """The server's state: the session manager, the hub, the connected clients."""

    def __init__(self, manager, hub: Hub, *, token: str | None, host: str, port: int,
                 prompt_limit: int = 5, prompt_window_s: float = 10.0) -> None:
        self.manager, self.hub = manager, hub
        self.token = token
        self.host, self.port = host, port
        self.prompt_limit, self.prompt_window_s = prompt_limit, prompt_window_s
        self.clients: set[Client] = set()
        self.switching = False
        # say() may interpret at once (between trials): off the event loop, one at a time, in order.
        self._say = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="chatmpc-say")

    # --- access ---------------------------------------------------------------------------

    def allowed_hosts(self) -> set[str]:
        hosts = set(LOOPBACK) | {self.host}
        return hosts if self.host not in ("0.0.0.0", "::") else set()

    def host_ok(self, host_header: str | None) -> bool:
        """Guards against DNS rebinding: the Host must name this server (any, with a token on 0.0.0.0)."""
        allowed = self.allowed_hosts()
        if not allowed:
            return True
        name = (host_header or "").rsplit(":", 1)[0] if not (host_header or "").startswith("[") \
            else (host_header or "").split("]")[0] + "]"
        return name in allowed

    def token_ok(self, provided: str | None) -> bool:
        if self.token is None:
            return True
        return provided is not None and hmac.compare_digest(provided.encode(), self.token.encode())

    def origin_ok(self, origin: str | None, host_header: str | None) -> bool:
        """A browser's WebSocket must come from this server's own page (same origin)."""
        if origin is None:
            return True  # not a browser: the token (when required) still guards it
        parts = urlsplit(origin)
        return parts.scheme in ("http", "https") and parts.netloc == (host_header or "")

    # --- the broadcaster ------------------------------------------------------------------

    async def broadcast_forever(self) -> None:
        cursor: dict = {}
        period = 1.0 / BROADCAST_HZ
        loop, woken = asyncio.get_running_loop(), asyncio.Event()
        self.hub.wake = lambda: loop.call_soon_threadsafe(woken.set)
        next_tick = time.perf_counter()
        while True:
            try:
                messages = self.hub.tick(cursor, self.manager.status())
            except Exception as exc:  # never let a bad frame stop the stream
                messages = [{"type": "error", "message": f"state error: {type(exc).__name__}: {exc}"}]
            for m in messages:
                if m.get("type") == "reload":
                    m = self.hello()
                self.send_all(m)
            if self.hub.image_due(cursor):  # the simulator's frame, encoded off the loop
                with contextlib.suppress(Exception):
                    image = await asyncio.to_thread(self.hub.image_message, cursor)
                    if image is not None:
                        self.send_all(image)
            # Every 1/25 s, or at once when a reply is ready.
            next_tick = max(next_tick + period, time.perf_counter())
            with contextlib.suppress(asyncio.TimeoutError):
                await asyncio.wait_for(woken.wait(), max(0.0, next_tick - time.perf_counter()))
            woken.clear()

    def hello(self) -> dict:
        return self.hub.hello(self.manager.status(), self.manager.configs, self.manager.config.stem)

    def send_all(self, message: dict) -> None:
        text = json.dumps(message, allow_nan=False, default=str)
        for client in list(self.clients):
            client.push(text)

    # --- a client's messages -----------------------------------------------------------------

    async def handle(self, client: Client, raw: str) -> dict | None:
        """Answer one message; returns an error reply for the sender, or None."""
        try:
            msg = json.loads(raw)
        except ValueError as exc:
            return _error("malformed", f"not JSON ({exc.msg} at character {exc.pos})")
        if not isinstance(msg, dict) or not isinstance(msg.get("type"), str):
            return _error("malformed", 'a message must be a JSON object with a "type" string')
        kind = msg["type"]
        if kind == "prompt":
            return self.prompt(client, msg.get("text"), msg.get("source", "console"))
        if kind == "control":
            action = msg.get("action")
            if action not in ACTIONS:
                return _error("bad_action", f"unknown action {action!r}; one of {', '.join(ACTIONS)}")
            if self.manager.control is None:
                return _error("no_session", "no session is running")
            getattr(self.manager.control, action)()
            self.hub.notice(action.replace("_", " "))
            return None
        if kind == "speed":
            factor = msg.get("factor")
            if isinstance(factor, bool) or not isinstance(factor, (int, float)) or not 0.25 <= factor <= 4:
                return _error("bad_speed", "speed factor must be a number from 0.25 to 4")
            self.manager.control.set_speed(float(factor))
            return None
        if kind == "switch":
            return await self.switch(msg.get("config"))
        if kind == "hello":
            client.push(json.dumps(self.hello(), allow_nan=False, default=str))
            if self.hub.image is not None:  # the latest simulator frame too
                image = await asyncio.to_thread(self.hub.image_message)
                if image is not None:
                    client.push(json.dumps(image))
            return None
        return _error("unknown_type", f"unknown message type {kind!r}")

    def prompt(self, client: Client, text, source) -> dict | None:
        if not isinstance(text, str) or not text.strip():
            return _error("bad_prompt", "a prompt must be a non-empty string")
        if len(text) > MAX_PROMPT:
            return _error("too_long", f"prompt too long: {len(text)} characters; at most {MAX_PROMPT}. Nothing changed.")
        now = time.monotonic()
        while client.prompt_times and now - client.prompt_times[0] > self.prompt_window_s:
            client.prompt_times.popleft()
        if len(client.prompt_times) >= self.prompt_limit:
            return _error("rate_limited", f"too many prompts: at most {self.prompt_limit} every "
                          f"{self.prompt_window_s:g} s from one page; wait a moment. Nothing changed.")
        if self.manager.control is None or self.switching:
            return _error("no_session", "no session is running yet; try again in a moment")
        client.prompt_times.append(now)
        source = source if source in ("console", "voice", "chip") else "console"
        self.hub.add_chat({"role": "user", "text": text.strip(), "source": source})
        self._say.submit(self._said, self.manager.control, text.strip(), source)
        return None

    def _said(self, control, text: str, source: str) -> None:
        try:
            control.say(text, source=source)
        except Exception as exc:  # reported on the page; the server keeps serving
            self.hub.notice(f"the prompt could not be passed on: {type(exc).__name__}: {exc}")

    async def switch(self, config_id) -> dict | None:
        if not isinstance(config_id, str):
            return _error("bad_config", "switch needs a config id")
        if config_id not in {c["id"] for c in self.manager.configs}:
            return _error("bad_config", f"unknown config {config_id!r}")
        if self.switching:
            return _error("busy", "already switching")
        self.switching = True
        self.hub.set_state("switching", config=config_id)
        try:
            await asyncio.to_thread(self.manager.switch, config_id)
        except Exception as exc:
            self.hub.set_state("failed", message=f"{type(exc).__name__}: {exc}")
            return _error("switch_failed", f"could not start {config_id}: {exc}")
        finally:
            self.switching = False
        return None


def _error(code: str, message: str) -> dict:
    return {"type": "error", "code": code, "message": message}


def _read_token(request_like) -> str | None:
    return request_like.query_params.get("token") or request_like.cookies.get("chatmpc_token")


def create_app(console: Console) -> FastAPI:
    @contextlib.asynccontextmanager
    async def lifespan(app):
        task = asyncio.create_task(console.broadcast_forever())
        try:
            yield
        finally:
            task.cancel()
            for client in list(console.clients):
                with contextlib.suppress(Exception):
                    await client.ws.close(code=1001)
            await asyncio.to_thread(console.manager.stop)

    app = FastAPI(lifespan=lifespan, docs_url=None, redoc_url=None, openapi_url=None)

    @app.middleware("http")
    async def guard(request: Request, call_next):
        if not console.host_ok(request.headers.get("host")):
            return PlainTextResponse("refused: unknown Host header", status_code=421)
        if not console.token_ok(_read_token(request)):
            return PlainTextResponse(
                "refused: this console needs its token; open the URL that chatmpc serve printed",
                status_code=403,
            )
        response = await call_next(request)
        response.headers["Content-Security-Policy"] = (
            "default-src 'self'; connect-src 'self' ws: wss:; img-src 'self' data:; "
            "style-src 'self'; script-src 'self'; object-src 'none'; base-uri 'none'; frame-ancestors 'none'"
        )
        response.headers["X-Content-Type-Options"] = "nosniff"
        response.headers["Referrer-Policy"] = "no-referrer"
        if console.token is not None and request.query_params.get("token"):
            response.set_cookie("chatmpc_token", console.token, httponly=True, samesite="strict")
        return response

    @app.get("/")
    async def index():
        return _static("index.html")

    @app.get("/static/{name}")
    async def static(name: str):
        return _static(name)

    @app.get("/api/state")
    async def state():
        return JSONResponse(console.hello())

    @app.websocket("/ws")
    async def ws(websocket: WebSocket):
        host = websocket.headers.get("host")
        if not console.host_ok(host) or not console.token_ok(_read_token(websocket)) \
                or not console.origin_ok(websocket.headers.get("origin"), host):
            await websocket.close(code=1008)
            return
        await websocket.accept()
        client = Client(websocket)
        client.push(json.dumps(console.hello(), allow_nan=False, default=str))
        if console.hub.image is not None:  # and the simulator's latest frame
            image = await asyncio.to_thread(console.hub.image_message)
            if image is not None:
                client.push(json.dumps(image))
        console.clients.add(client)
        sender = asyncio.create_task(_send_loop(client))
        try:
            while True:
                try:
                    raw = await websocket.receive_text()
                except KeyError:  # a binary frame
                    client.push(json.dumps(_error("malformed", "send JSON text frames")))
                    continue
                reply = await console.handle(client, raw)
                if reply is not None:
                    client.push(json.dumps(reply))
        except (WebSocketDisconnect, RuntimeError):
            pass
        finally:
            console.clients.discard(client)
            sender.cancel()

    return app


async def _send_loop(client: Client) -> None:
    try:
        while True:
            text = await client.queue.get()
            if client.lagging:
                await client.ws.close(code=1013)  # try again later: the page reconnects
                return
            await client.ws.send_text(text)
    except Exception:
        return


def _static(name: str) -> Response:
    path = STATIC / name
    suffix = Path(name).suffix
    if "/" in name or "\\" in name or name.startswith(".") or suffix not in TYPES or not path.is_file():
        return PlainTextResponse("not found", status_code=404)
    return Response(path.read_bytes(), media_type=TYPES[suffix],
                    headers={"Cache-Control": "no-cache"})
