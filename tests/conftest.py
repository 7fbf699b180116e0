import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
# Frozen plugins of earlier releases: installed and run by tests/compat, never collected here.
collect_ignore = ["compat/frozen"]
CONFIGS = ROOT / "configs"
sys.path.insert(0, str(Path(__file__).parent))

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MPLBACKEND", "Agg")
# Configs written in temporary folders extend the fixtures in tests/data: allowed, as a user
# allows a folder with --allow-path.
os.environ.setdefault("CHATMPC_ALLOW_PATH", str(ROOT / "tests" / "data"))


@pytest.fixture
def registry():
    """The real registry plus the fakes in tests/fakes.py."""
    import fakes

    from chatmpc_core.config.registry import load_registry

    return load_registry(extra_plugins=(("fakes", fakes),))


@pytest.fixture
def chatmpc():
    """Run the real CLI in a subprocess; returns CompletedProcess with text output."""

    def run(*args, env=None, input=None, cwd=None):
        return subprocess.run(
            [sys.executable, "-m", "chatmpc_core.cli.app", *map(str, args)],
            capture_output=True,
            text=True,
            env={**os.environ, **(env or {})},
            input=input,
            cwd=cwd or ROOT,
            timeout=300,
        )

    return run


def write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return path
