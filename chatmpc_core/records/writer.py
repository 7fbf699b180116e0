"""The run record, written as the run goes so that an interrupted run keeps what it did.

    OUT/config.yaml        the resolved config (after extends and --set)
    OUT/versions.json      Python, platform, package and plugin versions
    OUT/events.jsonl       one JSON object per event (prompts, markers, θ, replies, fallbacks)
    OUT/trajectories/trial_NN.csv
    OUT/summary.json       rewritten after every trial; ``complete`` is false until the end
    OUT/figures/*.png

Every file and field is documented in docs/record.md; ``RECORD_FORMAT`` is its version.
"""

from __future__ import annotations

import csv
import json
import math
import os
import platform
import stat
import sys
import time
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any, Iterable, Protocol, runtime_checkable

import yaml

from chatmpc_core.api.errors import ConfigError, Problem

RECORD_FORMAT = 2
"""The record format this code writes (docs/record.md). Records without ``record_format`` are
format 1. Bump it when a field changes meaning or goes away; adding fields does not need a bump."""

TRACKED_PACKAGES = (
    "chatmpc",
    "numpy",
    "pydantic",
    "pluggy",
    "pyyaml",
    "cvxpy",
    "clarabel",
    "daqp",
    "osqp",
    "scipy",
    "torch",
    "transformers",
    "sentence-transformers",
    "scikit-learn",
    "matplotlib",
)


def package_versions(extra: Iterable[str] = ()) -> dict[str, str | None]:
    out: dict[str, str | None] = {}
    for name in (*TRACKED_PACKAGES, *extra):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = None
    return out


def _jsonable(value: Any, _bad: list | None = None, _path: str = "") -> Any:
    """``value`` as strict JSON data: arrays as lists, NaN and ±inf as null (their paths are
    appended to ``_bad``)."""
    if hasattr(value, "tolist"):
        value = value.tolist()
    if isinstance(value, float) and not math.isfinite(value):
        if _bad is not None:
            _bad.append(_path or "value")
        return None
    if isinstance(value, dict):
        return {str(k): _jsonable(v, _bad, f"{_path}.{k}" if _path else str(k)) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v, _bad, f"{_path}[{i}]") for i, v in enumerate(value)]
    return value


def strict_json(data: Any, **dumps: Any) -> str:
    """Strict JSON text (RFC 8259: no NaN or Infinity). A non-finite number becomes null and
    the object gets ``"non_finite": [paths]`` so that the replacement is never silent."""
    bad: list[str] = []
    clean = _jsonable(data, bad)
    if bad and isinstance(clean, dict):
        clean = {**clean, "non_finite": bad}
    text = json.dumps(clean, allow_nan=False, **dumps)
    # Line breaks other than \n are escaped too, so a JSON-lines reader that splits at every
    # Unicode line break (str.splitlines) still sees one object per line.
    for ch in _LINE_BREAKS:
        text = text.replace(ch, f"\\u{ord(ch):04x}")
    return text


_LINE_BREAKS = "\x85\u2028\u2029"


# --- writing only inside the record's folder ----------------------------------------------------

_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)
_CLOEXEC = getattr(os, "O_CLOEXEC", 0)
_DIR_FLAGS = os.O_RDONLY | getattr(os, "O_DIRECTORY", 0) | _NOFOLLOW | _CLOEXEC


class UnsafeRecordPath(ConfigError):
    """A path in the record's folder is a link, or not a plain file or folder: refused."""


def _refuse(path: Path, what: str) -> UnsafeRecordPath:
    return UnsafeRecordPath(
        Problem(f"refusing to write the record: {what}", file=str(path))
    )


def _open_dir(parent_fd: int, name: str, where: Path, create: bool) -> int:
    if create:
        try:
            os.mkdir(name, 0o755, dir_fd=parent_fd)
        except FileExistsError:
            pass
    try:
        return os.open(name, _DIR_FLAGS, dir_fd=parent_fd)
    except OSError as exc:
        if os.path.islink(where):
            raise _refuse(where, "it is a symbolic link") from None
        raise _refuse(where, f"not a folder ({exc.strerror})") from None


def _check_part(part: str, root: Path) -> None:
    if part in ("", ".", "..") or "/" in part or "\\" in part or "\x00" in part:
        raise _refuse(root / part, "a file name must stay inside the record's folder")


class SafeFolder:
    """A folder that files are written into without ever following a link.

    The folder is opened once; every file and subfolder below it is opened relative to it with
    ``O_NOFOLLOW``, so a symbolic link planted in it (to a file or a folder) is refused, never
    written through, and a hard link to a file elsewhere is refused too. Names cannot leave it."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)
        self.fd: int | None = None
        self._open()

    def _open(self) -> None:
        if self.root.is_symlink():
            raise _refuse(self.root, "the output folder is a symbolic link")
        try:
            self.root.mkdir(parents=True, exist_ok=True)
        except FileExistsError:
            raise _refuse(self.root, "it exists and is not a folder") from None
        except OSError as exc:
            raise _refuse(self.root, f"cannot create the output folder ({exc.strerror})") from None
        try:
            self.fd = os.open(self.root, _DIR_FLAGS)
        except OSError as exc:
            raise _refuse(self.root, f"cannot open the output folder ({exc.strerror})") from None

    def _dir_of(self, rel: str, create: bool = True) -> tuple[int, str, Path]:
        if self.fd is None:
            # Written to after close (a session completing its summary): opened again, as
            # safely as the first time; never a path relative to the working directory.
            self._open()
        parts = rel.split("/")
        for part in parts:
            _check_part(part, self.root)
        fd, where = self.fd, self.root
        for part in parts[:-1]:
            where = where / part
            new = _open_dir(fd, part, where, create)
            if fd != self.fd:
                os.close(fd)
            fd = new
        return fd, parts[-1], where / parts[-1]

    def mkdir(self, rel: str) -> None:
        fd, name, _ = self._dir_of(rel + "/x")
        if fd != self.fd:
            os.close(fd)

    def open(self, rel: str, mode: str = "w", **kwargs: Any):
        """Open ``rel`` (a ``/``-separated path below the folder) for writing: ``w``, ``a``,
        ``wb`` or ``ab``. Raises UnsafeRecordPath for a link or anything but a plain file."""
        if mode not in ("w", "a", "wb", "ab"):
            raise ValueError(f"mode {mode!r}: the record is written only")
        fd, name, where = self._dir_of(rel)
        flags = os.O_WRONLY | os.O_CREAT | _NOFOLLOW | _CLOEXEC | getattr(os, "O_NONBLOCK", 0)
        if mode.startswith("a"):
            flags |= os.O_APPEND
        try:
            try:
                file_fd = os.open(name, flags, 0o644, dir_fd=fd)
            except OSError as exc:
                if os.path.islink(where):
                    raise _refuse(where, "it is a symbolic link") from None
                raise _refuse(where, f"cannot open ({exc.strerror})") from None
        finally:
            if fd != self.fd:
                os.close(fd)
        info = os.fstat(file_fd)
        if not stat.S_ISREG(info.st_mode) or info.st_nlink > 1:
            os.close(file_fd)
            what = "it is not a plain file" if not stat.S_ISREG(info.st_mode) else "it is a hard link to another file"
            raise _refuse(where, what)
        os.set_blocking(file_fd, True)
        if mode.startswith("w"):
            os.ftruncate(file_fd, 0)
        return os.fdopen(file_fd, mode, **kwargs)

    def write_text_atomic(self, rel: str, text: str) -> None:
        """Replace ``rel`` whole: written to a temporary file first, then renamed over it."""
        fd, name, where = self._dir_of(rel)
        try:
            if os.path.islink(where):
                raise _refuse(where, "it is a symbolic link")
            tmp = f".{name}.tmp"
            try:
                os.unlink(tmp, dir_fd=fd)  # a stale or planted one: removed, never followed
            except FileNotFoundError:
                pass
            except OSError as exc:
                raise _refuse(where, f"cannot remove {tmp} ({exc.strerror})") from None
            flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | _NOFOLLOW | _CLOEXEC
            try:
                tmp_fd = os.open(tmp, flags, 0o644, dir_fd=fd)
            except OSError as exc:
                raise _refuse(where, f"cannot write ({exc.strerror})") from None
            with os.fdopen(tmp_fd, "w", encoding="utf-8") as f:
                f.write(text)
            os.replace(tmp, name, src_dir_fd=fd, dst_dir_fd=fd)
        finally:
            if fd != self.fd:
                os.close(fd)

    def close(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


def write_json_atomic(path: Path, data: Any, folder: SafeFolder | None = None) -> None:
    """Write ``data`` as strict, indented JSON to ``path`` (replaced whole). With ``folder``,
    ``path`` is relative to it and written without following links."""
    text = strict_json(data, indent=2, ensure_ascii=False) + "\n"
    if folder is not None:
        folder.write_text_atomic(str(path), text)
        return
    own = SafeFolder(Path(path).parent)
    try:
        own.write_text_atomic(Path(path).name, text)
    finally:
        own.close()


class Record(Protocol):
    """What the runtime writes a run into: :class:`RunRecord` on disk, or a look-alike that
    keeps only what it needs (a sweep's row)."""

    def event(self, kind: str, **data: Any) -> None: ...
    def start_trajectory(self, trial: int, columns: list[str]) -> None: ...
    def row(self, values: list[Any]) -> None: ...
    def end_trajectory(self) -> None: ...
    def summary(self, data: dict) -> None: ...
    def close(self) -> None: ...


@runtime_checkable
class FileRecord(Record, Protocol):
    """a record with a folder of its own, which files (figures, videos) can be written into"""

    def open(self, rel: str, mode: str = "wb", **kwargs: Any): ...


class RunRecord:
    """The record of one run, written only inside ``out_dir`` and never through a link."""

    def __init__(
        self,
        out_dir: Path,
        config_data: dict,
        plugins: dict[str, str],
        meta: dict[str, Any] | None = None,
    ) -> None:
        """``meta`` (e.g. ``config_files``, ``replayed_from``) goes into versions.json; its
        ``replayed_from`` also into every summary."""
        self.meta = dict(meta or {})
        self.dir = Path(out_dir)
        self.folder = SafeFolder(self.dir)
        self.folder.mkdir("trajectories")
        self.start = time.time()
        with self.folder.open("config.yaml", "w", encoding="utf-8") as f:
            f.write(yaml.safe_dump(_jsonable(config_data), sort_keys=False, allow_unicode=True))
        write_json_atomic(
            "versions.json",
            {
                "record_format": RECORD_FORMAT,
                "python": sys.version.split()[0],
                "platform": platform.platform(),
                "packages": package_versions(sorted(set(plugins.values()) - {"chatmpc", "?"})),
                "plugins": plugins,
                "started": time.strftime("%Y-%m-%dT%H:%M:%S%z", time.localtime(self.start)),
                **self.meta,
            },
            self.folder,
        )
        self._events = self.folder.open("events.jsonl", "w", encoding="utf-8", buffering=1)
        self._trajectory = None
        self._writer = None

    def event(self, kind: str, **data: Any) -> None:
        row = {"t": round(time.time() - self.start, 6), "event": kind, **data}
        self._events.write(strict_json(row, ensure_ascii=False) + "\n")

    def start_trajectory(self, trial: int, columns: list[str]) -> None:
        self.end_trajectory()
        self._trajectory = self.folder.open(
            f"trajectories/trial_{trial:02d}.csv", "w", newline="", encoding="utf-8"
        )
        self._writer = csv.writer(self._trajectory)
        self._flushed = time.monotonic()
        self._writer.writerow(columns)

    def row(self, values: list[Any]) -> None:
        if self._writer is not None:
            self._writer.writerow(values)
            now = time.monotonic()
            if now - self._flushed >= 1.0:  # a killed run keeps all but its last second of rows
                self._trajectory.flush()
                self._flushed = now

    def end_trajectory(self) -> None:
        if self._trajectory is not None:
            self._trajectory.close()
            self._trajectory = self._writer = None

    def summary(self, data: dict) -> None:
        extra = {k: self.meta[k] for k in ("replayed_from",) if k in self.meta}
        closed = self.folder.fd is None  # the session completes the summary after the run
        write_json_atomic("summary.json", {"record_format": RECORD_FORMAT, **data, **extra}, self.folder)
        if closed:
            self.folder.close()

    def open(self, rel: str, mode: str = "wb", **kwargs: Any):
        """A file below the record's folder (e.g. ``figures/theta.png``), opened safely."""
        return self.folder.open(rel, mode, **kwargs)

    def close(self) -> None:
        self.end_trajectory()
        self._events.close()
        self.folder.close()
