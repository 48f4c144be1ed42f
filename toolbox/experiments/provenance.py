"""What a campaign run's result depends on beyond its configs: the toolbox's code and the data files
read at run time, as content hashes (for the resume key of :func:`toolbox.experiments.campaign.resume_key`).

* :func:`code_fingerprint`: one SHA-256 over every file of the ``toolbox`` package (sources, C templates,
  any data shipped in it; ``__pycache__`` excluded) and the link table the PyBullet plant builds its
  body from (``configs/robots/pepper_links.yaml``). It changes with any edit of the code, committed
  or not, which the version string alone does not; computed once per process (≈ 10 ms).
* :func:`input_files_fingerprint`: the content hash of each file a resolved scenario names beyond
  its robot and controller configs (the viability region files of ``supervisor.fallen_region``), so
  that a regenerated region redoes the runs that read it.
"""

from __future__ import annotations

import functools
import hashlib
from pathlib import Path
from typing import Any

from toolbox.control.recovery_bound import region_path
from toolbox.model.link_table import DEFAULT_LINKS_PATH

PACKAGE = Path(__file__).resolve().parents[1]


def _digest(path: Path) -> str:
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError:
        return "missing"


@functools.lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """SHA-256 (hex, 16 digits) of the package's files and the default link table (see the module)."""
    h = hashlib.sha256()
    files = [p for p in sorted(PACKAGE.rglob("*")) if p.is_file() and "__pycache__" not in p.parts]
    for p in files:
        h.update(p.relative_to(PACKAGE).as_posix().encode() + b"\0" + _digest(p).encode() + b"\n")
    h.update(b"links\0" + _digest(DEFAULT_LINKS_PATH).encode())
    return h.hexdigest()[:16]


def input_files_fingerprint(resolved: Any) -> dict[str, str]:
    """Content hash of each data file the resolved scenario ``resolved`` reads (a
    :class:`~toolbox.experiments.scenario.Scenario`), by its role; 'missing' for an unreadable one."""
    regions = resolved.controller_config.supervisor.fallen_region or {}
    return {f"fallen_region.{axis}": _digest(region_path(p)) for axis, p in sorted(regions.items())}
