"""``chatmpc serve``: the live console, a browser page on a running experiment.

The experiment runs in real time on its own thread through the runtime's ``run_session``; a
``Hub`` listener keeps the latest state; a FastAPI app serves the page (every asset from this
package's ``static`` folder) and one WebSocket that streams the state and takes prompts and
controls. Needs the ``web`` extra: ``pip install 'chatmpc[web]'``.
"""

from __future__ import annotations

import secrets
import threading
from dataclasses import dataclass, field
from pathlib import Path

LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "::1")


@dataclass
class Served:
    """A running console: its URL, its server and its session manager."""

    url: str
    server: object
    manager: object
    console: object
    thread: threading.Thread | None = None
    records: list[Path] = field(default_factory=list)

    def stop(self, timeout: float = 120.0) -> None:
        """Shut down as Ctrl-C does: stop the run, complete its record, close the server."""
        self.server.should_exit = True
        if self.thread is not None:
            self.thread.join(timeout)


def build(config: Path, *, host: str = "127.0.0.1", port: int = 8765, out: Path | None = None,
          overrides: list[str] | None = None, token: str | None = None, load=None,
          prompt_limit: int = 5, prompt_window_s: float = 10.0, log_level: str = "warning"):
    """Load ``config``, start its session (held before trial 1) and make the server (not started)."""
    import uvicorn

    from chatmpc_core.serve.app import Console, create_app
    from chatmpc_core.serve.hub import Hub
    from chatmpc_core.serve.manager import SessionManager

    if token is None and host not in LOOPBACK_HOSTS:
        token = secrets.token_urlsafe(24)
    hub = Hub()
    manager = SessionManager(Path(config), list(overrides or []), out, hub, load=load)
    manager.start()
    console = Console(manager, hub, token=token, host=host, port=port,
                      prompt_limit=prompt_limit, prompt_window_s=prompt_window_s)
    app = create_app(console)
    server = uvicorn.Server(uvicorn.Config(
        app, host=host, port=port, log_level=log_level, ws_max_size=64 * 1024,
        ws="websockets-sansio", lifespan="on", timeout_graceful_shutdown=2,
    ))
    shown = f"[{host}]" if ":" in host else host
    url = f"http://{shown}:{port}/" + (f"?token={token}" if token else "")
    return Served(url=url, server=server, manager=manager, console=console, records=manager.records)


def start_in_thread(config: Path, **kwargs) -> Served:
    """Serve on a background thread (tests, benchmarks); returns once the server listens."""
    served = build(config, **kwargs)
    served.thread = threading.Thread(target=served.server.run, name="chatmpc-serve", daemon=True)
    served.thread.start()
    import time

    deadline = time.monotonic() + 30
    while not served.server.started:
        if not served.thread.is_alive() or time.monotonic() > deadline:
            raise RuntimeError(f"the console did not start on {served.url}")
        time.sleep(0.02)
    return served
