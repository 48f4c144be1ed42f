"""The package layout is a pipeline of stages: every import points to the same or a lower stage, and no
two modules import each other in a circle.

The imports are read from the source with :mod:`ast` (module-level and inside functions, absolute and
relative), not by importing, so an import that only runs in some branch is checked too.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "toolbox"

STAGES: tuple[tuple[str, ...], ...] = (
    ("exceptions", "atomic"),  # foundation
    ("model",),
    ("qp",),
    ("mpc",),
    ("viability",),
    ("control",),
    ("estimation",),
    ("plants",),
    ("reports",),
    ("experiments",),
    ("export",),
    ("cli",),
)
"""Stages from low to high: the first part of a module's name after ``toolbox.`` names its stage."""

ROOT_CONSTANTS = frozenset({"__version__"})
"""Names defined in ``toolbox/__init__.py`` itself that any module may import (foundation level)."""

STAGE_OF = {part: level for level, parts in enumerate(STAGES) for part in parts}
API = "toolbox"  # toolbox/__init__.py: the public API, may import anything


def module_name(path: Path, root: Path = PACKAGE) -> str:
    """Dotted name of the module in ``path`` ('toolbox.mpc.tilt'; a package's __init__: the package)."""
    parts = list(path.relative_to(root.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def all_modules(root: Path = PACKAGE) -> dict[str, Path]:
    return {module_name(p, root): p for p in sorted(root.rglob("*.py"))}


def _resolve(name: str, modules: dict[str, Path]) -> str | None:
    """The longest prefix of dotted ``name`` that is a module of the package (None: outside it)."""
    parts = name.split(".")
    while parts:
        candidate = ".".join(parts)
        if candidate in modules:
            return candidate
        parts.pop()
    return None


def imports_of(path: Path, modules: dict[str, Path], root: Path = PACKAGE) -> list[tuple[int, str, str]]:
    """(line, imported module of the package, source text) for each import in ``path``."""
    me = module_name(path, root)
    package = me if path.name == "__init__.py" else me.rpartition(".")[0]
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found: list[tuple[int, str, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base_parts = package.split(".")
                base_parts = base_parts[: len(base_parts) - (node.level - 1)]
                base = ".".join(base_parts + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            targets = []
            for alias in node.names:
                if base == API and alias.name in ROOT_CONSTANTS:
                    targets.append("toolbox.exceptions")  # a constant of the root: foundation
                else:
                    targets.append(f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base)
        else:
            continue
        text = ast.get_source_segment(path.read_text(encoding="utf-8"), node) or ast.dump(node)
        for target in targets:
            resolved = _resolve(target, modules)
            if resolved is not None and resolved != me:
                found.append((node.lineno, resolved, " ".join(text.split())))
    return found


def stage_of(module: str) -> int | None:
    """Level of ``module`` in :data:`STAGES` (None for the public API ``toolbox``)."""
    if module == API:
        return None
    part = module.split(".")[1]
    if part not in STAGE_OF:
        raise AssertionError(f"{module}: stage '{part}' is not in the declared STAGES of {__file__}")
    return STAGE_OF[part]


def upward_imports(root: Path = PACKAGE) -> list[str]:
    """One line per import that points to a higher stage: 'file:line: import (stage a -> stage b)'."""
    modules = all_modules(root)
    bad = []
    for name, path in modules.items():
        mine = stage_of(name)
        if mine is None:
            continue
        for line, target, text in imports_of(path, modules, root):
            theirs = stage_of(target)
            if theirs is None or theirs > mine:
                where = path.relative_to(root.parent)
                target_stage = "public API" if theirs is None else "/".join(STAGES[theirs])
                bad.append(
                    f"{where}:{line}: {text!r} imports {target} "
                    f"(stage {'/'.join(STAGES[mine])} -> higher stage {target_stage})"
                )
    return bad


def import_cycles(root: Path = PACKAGE) -> list[str]:
    """Each circle of imports between modules once, as 'a -> b -> ... -> a' with the lines."""
    modules = all_modules(root)
    graph: dict[str, dict[str, str]] = {}
    for name, path in modules.items():
        edges: dict[str, str] = {}
        for line, target, text in imports_of(path, modules, root):
            edges.setdefault(target, f"{path.relative_to(root.parent)}:{line}: {text!r}")
        graph[name] = edges
    # Tarjan's strongly connected components: a component of more than one module holds a circle
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                components.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    out = []
    for comp in components:
        members = set(comp)
        # one concrete circle through the first member (breadth-first back to it, inside the component)
        start = comp[0]
        parents: dict[str, str] = {}
        frontier = [start]
        found = None
        while frontier and found is None:
            nxt = []
            for v in frontier:
                for w in graph[v]:
                    if w not in members:
                        continue
                    if w == start:
                        found = v
                        break
                    if w not in parents:
                        parents[w] = v
                        nxt.append(w)
                if found is not None:
                    break
            frontier = nxt
        path = [start]
        v = found
        while v != start:
            path.append(v)
            v = parents[v]
        path.append(start)
        path = path[:1] + path[1:-1][::-1] + path[-1:]
        steps = "; ".join(graph[a][b] for a, b in zip(path[:-1], path[1:], strict=True))
        out.append(f"{' -> '.join(path)} ({steps})")
    return out


def test_every_module_has_a_declared_stage():
    for name in all_modules():
        stage_of(name)


def test_no_import_points_to_a_higher_stage():
    bad = upward_imports()
    assert not bad, "upward imports:\n" + "\n".join(bad)


def test_no_import_cycle_between_modules():
    cycles = import_cycles()
    assert not cycles, "import cycles:\n" + "\n".join(cycles)


@pytest.fixture()
def fake_package(tmp_path: Path) -> Path:
    root = tmp_path / "toolbox"
    for folder in ("model", "mpc", "plants"):
        (root / folder).mkdir(parents=True)
        (root / folder / "__init__.py").write_text("")
    (root / "__init__.py").write_text('__version__ = "0"\n')
    (root / "exceptions.py").write_text("from toolbox import __version__\n")
    return root


def test_the_checks_catch_an_upward_import_and_a_cycle(fake_package: Path):
    root = fake_package
    (root / "model" / "a.py").write_text("import math\n\n\ndef f():\n    from toolbox.plants import b\n")
    (root / "plants" / "b.py").write_text("from ..model import a\nfrom toolbox.mpc.c import X\n")
    (root / "mpc" / "c.py").write_text("from toolbox.model.a import f\nX = 1\n")
    up = upward_imports(root)
    assert len(up) == 1 and up[0].startswith("toolbox/model/a.py:5: 'from toolbox.plants import b'"), up
    assert "higher stage plants" in up[0]
    cycles = import_cycles(root)
    assert cycles == [
        "toolbox.model.a -> toolbox.plants.b -> toolbox.model.a "
        "(toolbox/model/a.py:5: 'from toolbox.plants import b'; "
        "toolbox/plants/b.py:1: 'from ..model import a')"
    ]


def test_a_clean_package_passes(fake_package: Path):
    root = fake_package
    (root / "model" / "a.py").write_text("X = 1\n")
    (root / "mpc" / "c.py").write_text("from toolbox.model.a import X\nfrom . import d\n")
    (root / "mpc" / "d.py").write_text("from toolbox.exceptions import __version__\n")
    assert upward_imports(root) == [] and import_cycles(root) == []
