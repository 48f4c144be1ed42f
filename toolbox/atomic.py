"""Atomic file writes: a reader (or a killed run) never sees a half-written file.

Each write goes to a temporary file in the destination folder, is flushed to disk, then renamed over
the destination (``os.replace`` is atomic on POSIX and Windows for files on the same volume). The file
gets the permissions of a plain ``open()`` (0666 less the process umask, so 0644 by default), not the
0600 of :func:`tempfile.mkstemp`.

A process killed between the creation and the rename (SIGKILL, power loss) leaves its temporary file
behind. Temporary files are named ``.<name>.<host>-<pid>.<random>.tmp`` so that
:func:`remove_stale_temporaries` can later remove exactly those that are this module's and whose
writer is provably gone (same host, process no longer alive, or older than a day).
"""

from __future__ import annotations

import contextlib
import glob
import io
import json
import os
import re
import socket
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

STALE_AFTER_S = 86400.0
"""A temporary file older than this (s) is stale whatever its writer: no write takes a day."""

_UMASK_LOCK = threading.Lock()


def host_tag() -> str:
    """This machine's name reduced to letters, digits and '-' (part of the temporary file names)."""
    return re.sub(r"[^A-Za-z0-9-]", "-", socket.gethostname())[:40] or "host"


_TMP_NAME = re.compile(r"^\.(?P<name>.+)\.(?P<host>[A-Za-z0-9-]+)-(?P<pid>[0-9]+)\.[A-Za-z0-9_]+\.tmp$")


def current_umask() -> int:
    """The process umask (read by setting and restoring it, under a lock)."""
    with _UMASK_LOCK:
        mask = os.umask(0o022)
        os.umask(mask)
    return mask


def write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically, with mode 0666 & ~umask; first remove the stale
    temporaries a killed write of the same file left (:func:`is_stale_temporary`)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    for old in p.parent.glob(f".{glob.escape(p.name)}.*.tmp"):  # of a killed write of this file
        if is_stale_temporary(old):
            with contextlib.suppress(OSError):
                old.unlink()
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.{host_tag()}-{os.getpid()}.", suffix=".tmp", dir=p.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            if hasattr(os, "fchmod"):
                os.fchmod(f.fileno(), 0o666 & ~current_umask())
            os.fsync(f.fileno())
        os.replace(tmp, p)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def write_text(path: str | Path, text: str) -> None:
    write_bytes(path, text.encode("utf-8"))


def write_json(path: str | Path, obj: Any) -> None:
    write_text(path, json.dumps(obj, indent=2, allow_nan=False) + "\n")


def write_npz(path: str | Path, arrays: dict[str, np.ndarray]) -> None:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    write_bytes(path, buf.getvalue())


def cannot_create_in(folder: str | Path) -> str | None:
    """None if a file can really be created in the existing ``folder``, else why not (one phrase).

    Permission bits alone are not enough: a read-only mount passes ``os.access`` for root, and root
    passes every permission check; so an anonymous temporary file is created and dropped."""
    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        return exc.strerror or type(exc).__name__
    return None


def pid_alive(pid: int) -> bool:
    """Whether a process ``pid`` exists on this machine (a zombie counts as gone)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    except OSError:
        return False
    with contextlib.suppress(OSError):
        stat = Path(f"/proc/{pid}/stat").read_text()
        if stat.rsplit(")", 1)[1].split()[0] == "Z":
            return False
    return True


def is_stale_temporary(path: Path, now: float | None = None) -> bool:
    """Whether ``path`` is a temporary file of :func:`write_bytes` whose writer is gone: written on this
    host by a process that no longer runs, or older than :data:`STALE_AFTER_S` (from any host)."""
    m = _TMP_NAME.match(path.name)
    if m is None or not path.is_file() or path.is_symlink():
        return False
    return writer_gone(m["host"], int(m["pid"]), path, now)


def writer_gone(host: str, pid: int, stamp: Path, now: float | None = None) -> bool:
    """Whether the writer ``(host, pid)`` of something whose modification time is that of ``stamp`` is
    gone: ``stamp`` is older than :data:`STALE_AFTER_S`, or ``host`` is this host and ``pid`` (not this
    process) no longer runs. False if ``stamp`` cannot be read."""
    try:
        age = (time.time() if now is None else now) - stamp.stat().st_mtime
    except OSError:
        return False
    if age > STALE_AFTER_S:
        return True
    return host == host_tag() and pid != os.getpid() and not pid_alive(pid)


def remove_stale_temporaries(folder: str | Path, recursive: bool = True) -> list[Path]:
    """Delete the stale temporary files of :func:`write_bytes` under ``folder``; returns them.

    Only names of this module's pattern are considered (see :func:`is_stale_temporary`); other files
    are never touched."""
    root = Path(folder)
    if not root.is_dir():
        return []
    removed = []
    candidates = root.rglob(".*.tmp") if recursive else root.glob(".*.tmp")
    for p in candidates:
        if is_stale_temporary(p):
            with contextlib.suppress(OSError):
                p.unlink()
                removed.append(p)
    return removed
