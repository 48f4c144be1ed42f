"""Every ``py: NAME`` comment of the C templates names Python code that exists.

The generated C cites, next to each piece, the Python it mirrors; a rename in Python must not leave the C
citing a name that is gone (a reader would look for it in vain). Resolution: ``Class.attr`` against the
classes defined in the package, ``module.attr`` against the package's modules, a dotted ``toolbox.…`` path
by import, a bare name against the package's module-level names.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import re
from pathlib import Path

import pytest

import toolbox

TEMPLATES = Path(toolbox.__file__).parent / "export" / "templates"
REFERENCE = re.compile(r"py: ([A-Za-z_][A-Za-z0-9_.]*[A-Za-z0-9_])")


def _modules() -> dict[str, object]:
    found = {}
    for info in pkgutil.walk_packages(toolbox.__path__, "toolbox."):
        if info.name.startswith("toolbox.export.templates"):
            continue
        found[info.name] = importlib.import_module(info.name)
    return found


MODULES = _modules()


def _references() -> list[tuple[str, str]]:
    refs = []
    for template in sorted(TEMPLATES.glob("*.in")):
        for name in REFERENCE.findall(template.read_text(encoding="utf-8")):
            refs.append((template.name, name))
    return refs


def _resolves(name: str) -> bool:
    head, *rest = name.split(".")
    if head == "toolbox":
        parts = name.split(".")
        for cut in range(len(parts), 0, -1):
            module_name = ".".join(parts[:cut])
            if module_name in MODULES:
                return _has_path(MODULES[module_name], parts[cut:])
        return False
    candidates: list[object] = []
    for module_name, module in MODULES.items():
        if module_name.rsplit(".", 1)[-1] == head:
            candidates.append(module)
        obj = module.__dict__.get(head)
        if obj is not None and (not inspect.isclass(obj) or obj.__module__ == module_name):
            candidates.append(obj)
    return any(_has_path(c, rest) for c in candidates)


def _has_path(obj: object, attrs: list[str]) -> bool:
    for a in attrs:
        if not hasattr(obj, a):
            return False
        obj = getattr(obj, a)
    return True


def test_templates_cite_python() -> None:
    refs = _references()
    assert len(refs) > 30, "the templates cite their Python counterparts"


@pytest.mark.parametrize(("template", "name"), _references())
def test_reference_exists(template: str, name: str) -> None:
    assert _resolves(name), f"{template}: 'py: {name}' names nothing in the toolbox package"


@pytest.mark.parametrize("name", ["Mpc._shift", "_Sqp.solve", "toolbox.control.lag.gone", "NoSuchName"])
def test_stale_reference_is_caught(name: str) -> None:
    """Names that existed once (or never) are not resolved: the check can fail."""
    assert not _resolves(name)
