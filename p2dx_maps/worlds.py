"""Registry of the built-in worlds shipped as ARIA .map files in p2dx_maps/worlds/:
``WORLDS`` (name -> path), ``list_worlds()`` and ``load_world(name_or_path)``."""

from __future__ import annotations

from pathlib import Path

from p2dx_maps.map_format import load_map
from p2dx_maps.world import World

__all__ = ["WORLDS", "WORLD_DESCRIPTIONS", "UnknownWorldError", "list_worlds", "load_world"]

_DIR = Path(__file__).with_name("worlds")

WORLD_DESCRIPTIONS: dict[str, str] = {
    "office": "the paper's L-shaped office: (0,0) -> (12 m, 5 m), doors, open stretch, 3 boxes",
    "open_room": "10 x 10 m empty room, start near the west wall",
    "corridor": "straight corridor, 2 m wide, 20 m long",
    "cluttered": "10 x 10 m room with six boxes",
    "wall": "one long straight wall with open space on the other side",
}

WORLDS: dict[str, Path] = {name: _DIR / f"{name}.map" for name in WORLD_DESCRIPTIONS}


class UnknownWorldError(LookupError):
    """A world name that is neither built in nor an existing .map file."""


def list_worlds() -> list[tuple[str, str]]:
    """(name, description) of every built-in world."""
    return list(WORLD_DESCRIPTIONS.items())


def load_world(name_or_path: str) -> World:
    """A built-in world by name, or any .map file by path.

    Raises UnknownWorldError (listing the known names) for an unknown name, MapFormatError
    for a malformed file.
    """
    if name_or_path in WORLDS:
        return load_map(WORLDS[name_or_path], WORLD_DESCRIPTIONS[name_or_path])
    path = Path(name_or_path)
    if path.suffix == ".map" or path.exists():
        if not path.is_file():
            raise UnknownWorldError(f"map file not found: {name_or_path}")
        return load_map(path)
    known = ", ".join(sorted(WORLDS))
    raise UnknownWorldError(f"unknown world {name_or_path!r}; known worlds: {known}")
