"""The house's arrows: which room may import which, no import circle, no private name shared.

Rooms are the packages and the sub-packages of ``fusion_runtime``; docs/architecture.md draws
them. The graph is read from the source with ``ast``, including imports inside functions.
"""

from __future__ import annotations

from collections import defaultdict

from tests.support.imports import ImportEdge, imports_of, project_modules

# room -> the rooms it may import (besides itself). Anything not listed is forbidden.
ALLOWED: dict[str, frozenset[str]] = {
    "p2dx_records": frozenset(),
    "p2dx_interface": frozenset(),
    "p2dx_client": frozenset({"p2dx_interface"}),
    "p2dx_bridge": frozenset({"p2dx_records"}),
    "p2dx_maps": frozenset({"p2dx_records"}),
    "sim_device": frozenset({"p2dx_records", "p2dx_bridge", "p2dx_maps"}),
    "records": frozenset({"p2dx_records"}),
    "waypoints": frozenset(),
    "gc_pacer": frozenset(),
    "recovery": frozenset(),
    "side_guard": frozenset({"recovery"}),
    "echo_memory": frozenset(),
    "envelope": frozenset({"p2dx_maps"}),
    "retrace": frozenset(),
    "poses": frozenset(),
    "blackout": frozenset({"poses"}),
    "fusion": frozenset({"p2dx_records", "records"}),
    "config": frozenset({"fusion"}),
    "safety": frozenset({"config"}),
    "loop": frozenset({"p2dx_bridge", "records", "fusion", "config", "safety", "waypoints",
                       "gc_pacer", "recovery", "echo_memory", "blackout", "poses",
                       "envelope", "retrace", "side_guard"}),
    "telemetry": frozenset({"p2dx_records", "p2dx_interface", "records", "config"}),
    "report": frozenset({"p2dx_records", "p2dx_bridge", "p2dx_maps", "p2dx_interface", "records",
                         "fusion",
                         "config", "telemetry"}),
    "map_mission": frozenset({"p2dx_maps", "records", "fusion", "config", "waypoints",
                              "report"}),
    "mission": frozenset({"p2dx_bridge", "p2dx_maps", "p2dx_interface", "records", "waypoints",
                          "fusion", "config", "safety", "loop", "telemetry", "report",
                          "map_mission", "localization", "mapping", "envelope"}),
    "service": frozenset({"p2dx_bridge", "p2dx_maps", "p2dx_interface", "records", "waypoints",
                          "fusion", "config", "safety", "loop", "gc_pacer", "recovery",
                          "telemetry", "report", "map_mission", "mission", "localization",
                          "mapping", "blackout", "poses", "envelope"}),
    "ros2": frozenset({"p2dx_records", "p2dx_bridge", "p2dx_maps", "records", "config"}),
    "localization": frozenset({"p2dx_bridge", "p2dx_maps", "records", "config", "poses"}),
    "mapping": frozenset({"p2dx_maps", "records", "config"}),
    "experiments": frozenset({"p2dx_interface", "p2dx_client", "service", "localization", "p2dx_bridge",
        "p2dx_maps", "sim_device", "records", "waypoints",
                              "fusion", "config", "safety", "loop", "telemetry", "report",
                              "map_mission", "mission"}),
    "p2dx_benchmarks": frozenset({"p2dx_interface", "p2dx_client", "service", "ros2",
        "localization", "p2dx_bridge",
        "p2dx_maps", "sim_device", "records", "waypoints",
                             "fusion", "config", "safety", "loop", "telemetry", "report",
                             "map_mission", "mission", "experiments"}),
    "cli": frozenset({"p2dx_interface", "p2dx_client", "service", "localization", "p2dx_bridge",
        "p2dx_maps", "sim_device", "records", "waypoints",
                      "fusion", "config", "safety", "loop", "telemetry", "report",
                      "map_mission", "mission", "experiments", "p2dx_benchmarks", "ros2"}),
    "fusion_runtime": frozenset(),
}

_SUBPACKAGES = ("fusion", "telemetry", "report", "experiments", "service", "ros2", "cli",
                "localization", "mapping")


def room_of(module: str) -> str:
    """The room a dotted module name lives in."""
    parts = module.split(".")
    if parts[0] != "fusion_runtime" or len(parts) == 1:
        return parts[0]
    return parts[1]


def _edges() -> list[ImportEdge]:
    mods = project_modules()
    return [e for name, path in mods.items() for e in imports_of(name, path, mods)]


def test_every_room_is_known() -> None:
    rooms = {room_of(m) for m in project_modules()}
    assert rooms <= set(ALLOWED), f"rooms without rules: {sorted(rooms - set(ALLOWED))}"
    assert set(_SUBPACKAGES) <= rooms


def test_arrows_point_down_only() -> None:
    bad = [f"{e.source}:{e.line} imports {e.target}" for e in _edges()
           if room_of(e.source) != room_of(e.target)
           and room_of(e.target) not in ALLOWED[room_of(e.source)]]
    assert not bad, "imports against the house's arrows:\n" + "\n".join(bad)


def test_no_import_circle_between_modules() -> None:
    graph: dict[str, set[str]] = defaultdict(set)
    for e in _edges():
        if e.target != e.source:
            graph[e.source].add(e.target)
    # a package importing its own submodules is how packages re-export; not a circle of ours
    for src in list(graph):
        graph[src] = {t for t in graph[src] if not t.startswith(src + ".")}
    state: dict[str, int] = {}
    stack: list[str] = []
    circles: list[list[str]] = []

    def visit(node: str) -> None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                circles.append(stack[stack.index(nxt):] + [nxt])
            elif nxt not in state:
                visit(nxt)
        stack.pop()
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node)
    assert not circles, "import circles:\n" + "\n".join(" -> ".join(c) for c in circles)


def test_no_private_name_is_imported_across_modules() -> None:
    bad = [f"{e.source}:{e.line} imports {n} from {e.target}" for e in _edges()
           for n in e.names if n.startswith("_") and e.target != e.source]
    assert not bad, "\n".join(bad)


def test_the_rules_themselves_have_no_upward_pair() -> None:
    # If A may import B, B must not be allowed to import A: the rules are a partial order.
    pairs = [(a, b) for a, allowed in ALLOWED.items() for b in allowed if a in ALLOWED.get(b, ())]
    assert not pairs
