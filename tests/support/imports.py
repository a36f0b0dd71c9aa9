"""Read the project's own import graph from the source (ast, no import is executed)."""

from __future__ import annotations

import ast
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

__all__ = ["ROOT", "PACKAGES", "ImportEdge", "module_name", "project_modules", "imports_of"]

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("p2dx_records", "p2dx_interface", "p2dx_client", "p2dx_bridge", "p2dx_maps", "sim_device",
            "fusion_runtime", "p2dx_benchmarks")


@dataclass(frozen=True, slots=True)
class ImportEdge:
    """One import statement of a project module: who imports what (and which names), where."""

    source: str
    target: str
    names: tuple[str, ...]
    line: int


def module_name(path: Path) -> str:
    """Dotted module name of a source file under ROOT (``pkg/__init__.py`` -> ``pkg``)."""
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def project_modules() -> dict[str, Path]:
    """Every module of the project's packages, by dotted name."""
    mods: dict[str, Path] = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            mods[module_name(path)] = path
    return mods


def _resolve(target: str, known: dict[str, Path]) -> str:
    """The project module an import names: ``a.b.c`` may be a name ``c`` inside module ``a.b``."""
    while target and target not in known:
        target = target.rpartition(".")[0]
    return target


def imports_of(name: str, path: Path, known: dict[str, Path]) -> Iterator[ImportEdge]:
    """Every import of a project module inside ``path``, anywhere in the file (also in functions)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    is_pkg = path.name == "__init__.py"
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] in PACKAGES:
                    yield ImportEdge(name, _resolve(alias.name, known), (), node.lineno)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = name.split(".") if is_pkg else name.split(".")[:-1]
                anchor = anchor[: len(anchor) - (node.level - 1)]
                base = ".".join([*anchor, base] if base else anchor)
            if base.split(".")[0] not in PACKAGES:
                continue
            for alias in node.names:
                full = f"{base}.{alias.name}"
                target = full if full in known else _resolve(base, known)
                names = () if full in known else (alias.name,)
                yield ImportEdge(name, target, names, node.lineno)
