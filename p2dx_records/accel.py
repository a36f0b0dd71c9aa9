"""The one switch between the C twins and their Python references: ``load`` hands a twin its
C module, or None with the reason (not built, turned off, another Python than the C reproduces).

``P2DX_PURE_PYTHON=1`` turns every C twin off; each twin's older variable (``P2DX_PYTHON_RAYS``,
``_STEPS``, ``_EMULATOR``, ``_FRAMING``, ``_CORE``) still turns its own twin off. The Python
bodies are the definition; a C twin only repeats their float operations (docs/architecture.md).
"""

from __future__ import annotations

import importlib
import os
import sys
from dataclasses import dataclass
from types import ModuleType

__all__ = ["PURE_PYTHON_ENV", "Accel", "load", "built", "pure_python", "loaded"]

#: the environment variable that keeps every C twin off
PURE_PYTHON_ENV = "P2DX_PURE_PYTHON"

_LOADED: dict[str, Accel] = {}


def _set(name: str) -> bool:
    return os.environ.get(name, "") not in ("", "0")


def pure_python() -> bool:
    """Whether ``P2DX_PURE_PYTHON`` asks for the Python references everywhere."""
    return _set(PURE_PYTHON_ENV)


@dataclass(frozen=True, slots=True)
class Accel:
    """A C twin as its Python module sees it.

    name: the extension's module name; module: the extension when it is to be used, else None;
    reason: ``"in use"``, ``"not built (...)"``, ``"disabled by P2DX_PURE_PYTHON=1"`` (or the
    twin's own variable), or ``"Python 3.12: ..."`` when the C reproduces another version.
    """

    name: str
    module: ModuleType | None
    reason: str

    @property
    def in_use(self) -> bool:
        """Whether the C module runs."""
        return self.module is not None


def built(name: str) -> ModuleType | None:
    """The extension ``name`` when it imports, whatever the switches say (the tests compare it
    with the Python references directly); None when it is not built."""
    try:
        return importlib.import_module(name)
    except ImportError:
        return None


def load(name: str, alias: str | None = None,
         python: tuple[int, int] | None = None) -> Accel:
    """The C twin ``name`` (e.g. ``"p2dx_bridge._framing"``) for its Python module.

    ``alias``: the twin's own older variable, honoured as P2DX_PURE_PYTHON is; ``python``: the
    only (major, minor) version whose float results the C reproduces (None: any). The answer
    is kept, so ``loaded()`` says what every twin asked for runs.
    """
    if pure_python():
        acc = Accel(name, None, f"disabled by {PURE_PYTHON_ENV}=1")
    elif alias is not None and _set(alias):
        acc = Accel(name, None, f"disabled by {alias}=1")
    else:
        try:
            module = importlib.import_module(name)
        except ImportError as exc:
            acc = Accel(name, None, f"not built ({exc})")
        else:
            here = sys.version_info[:2]
            if python is not None and here != python:
                acc = Accel(name, None,
                            f"Python {here[0]}.{here[1]}: the C reproduces Python "
                            f"{python[0]}.{python[1]}'s float results")
            else:
                acc = Accel(name, module, "in use")
    _LOADED[name] = acc
    return acc


def loaded() -> dict[str, Accel]:
    """Every C twin asked for so far, by module name, with what runs and why."""
    return dict(_LOADED)
