"""The staging folder of an export: the library is generated in a temporary folder, then moved to
``--out``, so that ``--out`` never holds half an export.

A killed export (SIGKILL, power loss) leaves its staging folder in the temporary directory. Each one is
named ``toolbox_export_<host>-<pid>_<random>`` and holds a marker file :data:`MARKER`, so that the next
export removes exactly the folders that are provably this toolbox's and stale: made on this host by a
process that no longer runs, or older than a day.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import tempfile
from pathlib import Path

from toolbox.atomic import host_tag, writer_gone

PREFIX = "toolbox_export_"
MARKER = ".toolbox_export_staging"
_NAME = re.compile(rf"^{PREFIX}(?P<host>[A-Za-z0-9-]+)-(?P<pid>[0-9]+)_[A-Za-z0-9_]+$")


def make_staging(parent: str | Path | None = None) -> Path:
    """A new, empty staging folder (with its marker) in ``parent`` (default: the temporary directory)."""
    folder = Path(tempfile.mkdtemp(prefix=f"{PREFIX}{host_tag()}-{os.getpid()}_", dir=parent))
    (folder / MARKER).write_text(f"{os.getpid()}\n")
    return folder


def is_stale_staging(folder: Path, now: float | None = None) -> bool:
    """Whether ``folder`` is a staging folder of :func:`make_staging` whose export process is gone."""
    m = _NAME.match(folder.name)
    if m is None or folder.is_symlink() or not folder.is_dir() or not (folder / MARKER).is_file():
        return False
    return writer_gone(m["host"], int(m["pid"]), folder / MARKER, now)


def remove_stale_staging(parent: str | Path | None = None) -> list[Path]:
    """Delete the stale staging folders in ``parent`` (default: the temporary directory); returns them."""
    root = Path(parent or tempfile.gettempdir())
    removed = []
    with contextlib.suppress(OSError):
        for folder in root.glob(f"{PREFIX}*"):
            if is_stale_staging(folder):
                shutil.rmtree(folder, ignore_errors=True)
                removed.append(folder)
    return removed
