"""Run directories (SPEC §7): one directory per command, written atomically, never overwritten.

``run.json`` says ``running`` while the command works and ``ok``, ``failed`` or ``interrupted``
(Ctrl-C) at the end. Every file goes through a temporary file and an atomic rename, so a run
killed at any moment leaves either the old file or the new one, never half of one; and ``ok``
is written last.
"""

from __future__ import annotations

import contextlib
import json
import os
import platform
import socket
import subprocess
import tempfile
import time
from collections.abc import Callable, Iterator, Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from fishexp import interrupts
from fishexp.csvio import csv_text
from fishexp.errors import InputError

RESULTS_ROOT = Path("results")
FILE_MODE = 0o644


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same directory and a rename."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.chmod(tmp, FILE_MODE)  # mkstemp makes it private; results are meant to be shared
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def _jsonable(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, float) and not np.isfinite(value):
        return None  # JSON has no NaN/inf
    if isinstance(value, Path):
        return str(value)
    return value


def atomic_write_json(path: Path, data: Mapping[str, Any]) -> None:
    atomic_write_text(path, json.dumps(_jsonable(data), indent=2) + "\n")


def _git_commit() -> str | None:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5,
            cwd=Path(__file__).resolve().parent,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None if out.returncode == 0 else None


def _versions() -> dict[str, str | None]:
    from importlib import metadata

    def version(dist: str) -> str | None:
        try:
            return metadata.version(dist)
        except metadata.PackageNotFoundError:
            return None

    return {
        "fishexp": version("fishexp"),
        "python": platform.python_version(),
        "casadi": version("casadi"),
        "numpy": np.__version__,
    }


def _now() -> str:
    return datetime.now(UTC).astimezone().isoformat(timespec="seconds")


def default_run_path(name: str, root: Path = RESULTS_ROOT) -> Path:
    """``results/<YYYYmmdd-HHMMSS>-<name>``; a suffix ``-2``, ``-3``... when the second is taken."""
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    path = root / f"{stamp}-{name}"
    n = 2
    while path.exists():
        path = root / f"{stamp}-{name}-{n}"
        n += 1
    return path


class RunDirectory:
    """One run's directory and its ``run.json`` bookkeeping."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.info: dict[str, Any] = {}
        self._t0 = 0.0

    @classmethod
    def create(cls, name: str, out: Path | None = None, root: Path = RESULTS_ROOT) -> RunDirectory:
        """Create a new, empty run directory; an existing ``out`` is refused (InputError)."""
        path = Path(out) if out is not None else default_run_path(name, root)
        if path.exists():
            raise InputError(f"{path}: already exists; fishexp never overwrites a run (choose another --out)")
        try:
            path.mkdir(parents=True)
        except OSError as exc:
            raise InputError(f"{path}: cannot create the run directory: {exc}") from None
        return cls(path)

    # ----------------------------------------------------------------- files
    def file(self, name: str) -> Path:
        return self.path / name

    def write_text(self, name: str, text: str) -> Path:
        atomic_write_text(self.file(name), text)
        return self.file(name)

    def write_json(self, name: str, data: Mapping[str, Any]) -> Path:
        atomic_write_json(self.file(name), data)
        return self.file(name)

    def write_csv(self, name: str, columns: Mapping[str, Any]) -> Path:
        return self.write_text(name, csv_text(columns))

    def write_bytes(self, name: str, data: bytes) -> Path:
        atomic_write_bytes(self.file(name), data)
        return self.file(name)

    def update_metrics(self, section: str, metrics: Mapping[str, Any]) -> None:
        """Merge one section (``plan``, ``track``...) into ``metrics.json``."""
        path = self.file("metrics.json")
        data = json.loads(path.read_text()) if path.exists() else {}
        data[section] = dict(metrics)
        self.write_json("metrics.json", data)

    # ----------------------------------------------------------------- status
    def start(self, command: str, argv: list[str], seed: int | None) -> None:
        self._t0 = time.perf_counter()
        self.info = {
            "status": "running",
            "command": command,
            "argv": list(argv),
            "start_time": _now(),
            "end_time": None,
            "wall_time_s": None,
            "versions": _versions(),
            "git_commit": _git_commit(),
            "host": socket.gethostname(),
            "pid": os.getpid(),
            "seed": seed,
            "error": None,
        }
        self.write_json("run.json", self.info)

    def finish(self, status: str, error: str | None = None,
               before: Callable[[dict[str, Any]], None] | None = None) -> None:
        """Record how the run ended. ``before(info)`` runs with the final ``run.json`` contents
        just before it is written (the report needs them; ``ok`` must stay the last write). An
        exception in ``before`` turns an ``ok`` run into a failed one."""
        self.info.update(status=status, end_time=_now(),
                         wall_time_s=round(time.perf_counter() - self._t0, 4), error=error)
        if before is not None:
            try:
                before(dict(self.info))
            except Exception as exc:
                if status == "ok":
                    self.info.update(status="failed", error=f"writing the report failed: {exc}")
                    self.write_json("run.json", self.info)
                    raise
        self.write_json("run.json", self.info)

    @contextlib.contextmanager
    def running(self, command: str, argv: list[str], seed: int | None,
                before_finish: Callable[[dict[str, Any]], None] | None = None) -> Iterator[RunDirectory]:
        """Mark the run running, then ok; failed with the error of any exception that escapes;
        interrupted on Ctrl-C (``KeyboardInterrupt``), so that a sweep re-runs it.
        ``before_finish`` (e.g. the report writer) runs with the final ``run.json`` contents."""
        self.start(command, argv, seed)
        try:
            yield self
        except KeyboardInterrupt:
            self.finish("interrupted", interrupts.message(), before_finish)
            raise
        except BaseException as exc:
            message = str(exc) or type(exc).__name__
            self.finish("failed", f"{type(exc).__name__}: {message}", before_finish)
            raise
        try:
            self.finish("ok", before=before_finish)
        except KeyboardInterrupt:
            # Ctrl-C while the report of a finished run is written (a sweep's pooled case
            # stayed "running" that way): the run did not end ok.
            self.finish("interrupted", interrupts.message())
            raise


def read_json(path: Path, required: bool = True) -> dict[str, Any]:
    """A run directory's JSON file (``run.json``, ``metrics.json``) as a dict; ``{}`` for a
    missing file that is not ``required``. ``InputError`` naming the file when it cannot be read
    or is not a JSON object (a truncated or hand-edited file is bad input, not a crash)."""
    path = Path(path)
    if not required and not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: cannot be read: {exc}") from None
    if not isinstance(data, dict):
        raise InputError(f"{path}: cannot be read: not a JSON object")
    return data


def process_gone(info: Mapping[str, Any]) -> bool:
    """Whether the process a ``run.json`` names is known to be gone (on this host only; a
    process of another user with that number counts as alive)."""
    pid = info.get("pid")
    if not isinstance(pid, int) or info.get("host") != socket.gethostname():
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False
    try:  # a zombie (killed, its parent has not reaped it yet) is gone too (Linux only)
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
    except (OSError, IndexError):
        return False


def mark_stopped(path: Path, error: str, wait_s: float = 0.0) -> bool:
    """Record a run whose process was killed before it could say so (a sweep's pooled worker
    dies at once on a SIGTERM to the group) as ``interrupted`` with ``error``; only a
    ``run.json`` that still says ``running`` and whose process is gone (within ``wait_s``: a
    killed process takes a moment to vanish) is touched. Returns whether it was."""
    run_json = Path(path) / "run.json"
    try:
        info = json.loads(run_json.read_text())
    except (OSError, ValueError):
        return False
    if not isinstance(info, dict) or info.get("status") != "running":
        return False
    deadline = time.monotonic() + wait_s
    while not process_gone(info):
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.02)
    info.update(status="interrupted", end_time=_now(), error=error)
    atomic_write_json(run_json, info)
    return True


def read_run_status(path: Path) -> str | None:
    """The status in ``path/run.json``, or None when it is missing or unreadable."""
    try:
        return json.loads((Path(path) / "run.json").read_text()).get("status")
    except (OSError, ValueError, AttributeError):
        return None

