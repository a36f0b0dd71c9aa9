"""The indexed queries of World (segment grid, ray walk) give the brute-force answers of
ReferenceWorld over many random poses on several worlds: the office, seeded random offices,
an AMROffice-style map, a dense point map (every DATA point a 50 mm box, points 10-20 mm
apart, as AMRISim's AMROffice.map) and, when it is there, AMROffice.map itself."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest

from p2dx_maps.map_format import parse_map
from p2dx_maps.segment_grid import SegmentGrid
from p2dx_maps.world import RAYCAST, World
from p2dx_maps.world_gen import random_office
from p2dx_maps.world_reference import ReferenceWorld, reference_of
from p2dx_maps.worlds import load_world

DATA = Path(__file__).with_name("data")
BODY = (210.0, 301.0, 212.5)  # front, rear, half width mm (P2DX)


def dense_point_map() -> World:
    """Two walls of overlapping 50 mm point boxes, a free-standing pillar of points and a
    few lines, in a 12 x 8 m area."""
    rng = np.random.default_rng(5)
    pts: list[tuple[float, float]] = []
    x = -6000.0
    while x < 6000.0:
        pts += [(x, -4000.0 + rng.uniform(-8, 8)), (x, 4000.0 + rng.uniform(-8, 8))]
        x += rng.uniform(10.0, 20.0)
    for a in np.linspace(0.0, 2 * math.pi, 60, endpoint=False):
        pts.append((1500.0 + 300.0 * math.cos(a), 500.0 + 300.0 * math.sin(a)))
    lines = ["-6000 -4000 -6000 4000", "6000 -4000 6000 4000", "-2000 1000 0 2500"]
    text = "\n".join(["2D-Map", "LINES", *lines, "DATA",
                      *(f"{round(px)} {round(py)}" for px, py in pts)])
    return parse_map(text, name="dense_points")


def _worlds() -> list[tuple[str, World]]:
    out = [("office", load_world("office")),
           ("random_office_0", random_office(0)), ("random_office_7", random_office(7)),
           ("amroffice_like", load_world(str(DATA / "amroffice_like.map"))),
           ("dense_points", dense_point_map())]
    root = os.environ.get("AMRISIM")
    if root and (Path(root) / "AMROffice.map").is_file():
        out.append(("AMROffice", load_world(str(Path(root) / "AMROffice.map"))))
    return out


WORLDS = _worlds()


def _poses(world: World, n: int, seed: int) -> np.ndarray:
    """(n, 3) poses: half anywhere around the world, half just beside a random segment
    (so contacts, grazing rays and near ties are common)."""
    rng = np.random.default_rng(seed)
    xmin, ymin, xmax, ymax = world.bounds
    free = np.column_stack([rng.uniform(xmin - 1000, xmax + 1000, n // 2),
                            rng.uniform(ymin - 1000, ymax + 1000, n // 2)])
    seg = world.segments[rng.integers(0, len(world.segments), n - n // 2)]
    t = rng.uniform(0.0, 1.0, len(seg))[:, None]
    near = seg[:, 0:2] + t * (seg[:, 2:4] - seg[:, 0:2]) + rng.normal(0.0, 250.0, (len(seg), 2))
    xy = np.concatenate([free, near])
    return np.column_stack([xy, rng.uniform(-math.pi, math.pi, n)])


def _n(world: World) -> int:
    return 80 if len(world.segments) > 20000 else 400


def _close(a: object, b: object) -> None:
    np.testing.assert_allclose(np.asarray(a, dtype=float), np.asarray(b, dtype=float),
                               rtol=1e-12, atol=1e-9)

_RAYCAST = RAYCAST  # the ray walk's C twin as p2dx_maps.world loaded it

@pytest.fixture(scope="module", params=WORLDS, ids=[name for name, _ in WORLDS])
def pair(request: pytest.FixtureRequest) -> tuple[World, ReferenceWorld]:
    world = request.param[1]
    return world, reference_of(world)


def test_ray_casting_matches_brute_force(pair: tuple[World, ReferenceWorld]) -> None:
    world, ref = pair
    poses = _poses(world, _n(world), 1)
    hits = 0
    for max_range in (5000.0, 1200.0):
        d, c = world.raycast_hits(poses[:, :2], poses[:, 2], max_range)
        rd, rc = ref.raycast_hits(poses[:, :2], poses[:, 2], max_range)
        _close(d, rd)
        _close(c, rc)
        hits += int(np.isfinite(d).sum())
    assert hits > len(poses) // 4  # the rays do meet the walls


def test_one_ray_matches_brute_force(pair: tuple[World, ReferenceWorld]) -> None:
    world, ref = pair
    for x, y, th in _poses(world, 60, 2).tolist():
        dx, dy = math.cos(th), math.sin(th)
        _close(world.cast_ray(x, y, dx, dy, 5000.0), ref.cast_ray(x, y, dx, dy, 5000.0))


def test_the_c_ray_walk_is_built() -> None:
    """The install compiles p2dx_maps/_raycast.c (gcc and the Python headers are part of the
    setup): a missing extension would only make the emulator slower, so it is caught here."""
    import p2dx_maps.world as world_module
    from p2dx_records.accel import built

    assert built("p2dx_maps._raycast") is not None
    if world_module.RAYCAST.in_use:  # P2DX_PURE_PYTHON=1 asks for the Python walk
        assert world_module._NativeRayGrid is not None
        assert WORLDS[0][1].prepare()._tables.native is not None


def test_the_c_ray_walk_gives_the_python_walks_bits(pair: tuple[World, ReferenceWorld],
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    """Ray by ray, the walk in C and the walk in Python give the same distance and the same
    cosine, to the last bit: from anywhere around the world and just beside its segments, in
    every direction and along the axes, with short, long and unbounded ranges (with the built
    C put back in under P2DX_PURE_PYTHON=1)."""
    import p2dx_maps.world as world_module
    from p2dx_records.accel import built

    world = pair[0]
    if not world_module.RAYCAST.in_use:
        c_rays = built("p2dx_maps._raycast")
        if c_rays is None:
            pytest.skip("p2dx_maps._raycast is not built")
        monkeypatch.setattr(world_module, "_NativeRayGrid", c_rays.RayGrid)
        w = world
        world = World(w.name, w.walls, w.obstacles, w.start, w.goal, w.description, w.places,
                      w.forbidden)  # its tables built afresh, with the C grid
        assert world._native() is not None
    poses = _poses(world, 6 * _n(world), 3)
    hits = 0
    for k, (x, y, th) in enumerate(poses.tolist()):
        axis = k % 5
        dx, dy = ((math.cos(th), math.sin(th)), (1.0, 0.0), (-1.0, 0.0), (0.0, 1.0),
                  (0.0, -1.0))[axis]
        for max_range in (300.0, 5000.0, math.inf):
            fast = world.cast_ray(x, y, dx, dy, max_range)
            assert fast == world.cast_ray_python(x, y, dx, dy, max_range), (x, y, dx, dy)
            hits += fast[0] != math.inf
    assert hits > len(poses)


def test_the_c_ray_walk_refuses_tables_that_do_not_fit() -> None:
    from p2dx_maps._raycast import RayGrid

    f = np.zeros(2)
    ok = dict(x0=0.0, y0=0.0, x1=10.0, y1=10.0, cell_mm=5.0, ncols=2, nrows=2, margin_mm=1.0,
              parallel_eps=1e-12, starts=np.array([0, 1, 1, 2, 2], dtype=np.intp),
              order=np.array([0, 1], dtype=np.intp), ax=f, ay=f, ex=f, ey=f, len2=f + 1.0)
    assert RayGrid(**ok).cast(1.0, 1.0, 1.0, 0.0, 100.0) == (math.inf, 0.0)
    for change, match in (({"len2": np.ones(3)}, "different lengths"),
                          ({"starts": np.array([0, 2, 1, 2, 2], dtype=np.intp)}, "rise"),
                          ({"order": np.array([0, 5], dtype=np.intp)}, "outside"),
                          ({"ncols": 3}, "ncols"),
                          ({"ax": np.zeros(2, dtype=np.float32)}, "format")):
        with pytest.raises((ValueError, TypeError), match=match):
            RayGrid(**{**ok, **change})


def test_clearance_and_nearby_match_brute_force(pair: tuple[World, ReferenceWorld]) -> None:
    world, ref = pair
    poses = _poses(world, _n(world), 3)
    _close(world.clearance(poses[:, :2]), ref.clearance(poses[:, :2]))
    for x, y, _ in poses[:60].tolist():
        for radius in (300.0, 970.0):
            assert np.array_equal(world.nearby(x, y, radius), ref.nearby(x, y, radius))
        assert world.collides_circle(x, y, 250.0) == ref.collides_circle(x, y, 250.0)


def test_body_collision_and_clearance_match_brute_force(
        pair: tuple[World, ReferenceWorld]) -> None:
    world, ref = pair
    hits = 0
    for x, y, th in _poses(world, _n(world) // 2, 4).tolist():
        got = world.collides_box(x, y, th, *BODY)
        assert got == ref.collides_box(x, y, th, *BODY), (x, y, th)
        hits += got
        for radius in (2000.0, 150.0):
            _close(world.box_clearance(x, y, th, *BODY, radius=radius),
                   ref.box_clearance(x, y, th, *BODY, radius=radius))
    assert hits > 0


def test_a_guess_of_the_clearance_changes_nothing_but_the_work(
        pair: tuple[World, ReferenceWorld]) -> None:
    world, _ = pair
    rng = np.random.default_rng(8)
    for x, y, th in _poses(world, 40, 5).tolist():
        want = world.box_clearance_python(x, y, th, *BODY)
        # upper bounds, from tight to loose, and a guess below the answer (a wrong hint)
        for guess in (want, want + 1.0, want + float(rng.uniform(0, 3000)), 0.5 * want):
            got = world.box_clearance_python(x, y, th, *BODY, guess_mm=guess)
            assert got == want, (x, y, th)


def test_the_c_clearance_agrees_with_the_python_search(
        pair: tuple[World, ReferenceWorld]) -> None:
    """Pose by pose, the body clearance in C and in Python agree to within rounding (C's
    hypot against math.hypot): touching (0), out of reach (inf) and in between, for the
    p2dx body and a small one, a tight radius and a wide one."""
    world = pair[0]
    kinds = {"touch": 0, "none": 0, "clear": 0}
    for x, y, th in _poses(world, 2 * _n(world), 9).tolist():
        for body in (BODY, (60.0, 40.0, 30.0)):
            for radius in (150.0, 2000.0, 6000.0):
                fast = world.box_clearance(x, y, th, *body, radius=radius)
                slow = world.box_clearance_python(x, y, th, *body, radius=radius)
                if fast in (0.0, math.inf) or slow in (0.0, math.inf):
                    assert fast == slow, (x, y, th, body, radius)
                    kinds["touch" if fast == 0.0 else "none"] += 1
                else:
                    assert abs(fast - slow) <= 1e-9 * max(1.0, slow), (x, y, th, body, radius)
                    kinds["clear"] += 1
    assert min(kinds.values()) > 0, kinds


@pytest.mark.skipif(not _RAYCAST.in_use,
                    reason="the C walk is not in use (P2DX_PURE_PYTHON=1 or not built)")
def test_the_c_clearance_far_outside_the_grid_and_with_no_limit() -> None:
    """Centres outside the grid's box, within the reach of a segment and beyond it, and an
    unbounded radius (every segment counts): the C search gives the Python answer; a centre
    that is not finite is refused rather than searched."""
    world = load_world("office").prepare()
    xmin, ymin, xmax, ymax = world.bounds
    for x, y in ((xmin - 3000.0, ymin - 10.0), (xmax + 800.0, 0.5 * (ymin + ymax)),
                 (xmax + 5e4, ymax + 5e4), (-1e15, 3.0)):
        for radius in (2000.0, 1e5, math.inf):
            fast = world.box_clearance(x, y, 0.3, *BODY, radius=radius)
            slow = world.box_clearance_python(x, y, 0.3, *BODY, radius=radius)
            assert fast == pytest.approx(slow, rel=1e-12) or fast == slow == math.inf
    assert world.box_clearance(xmax + 5e4, ymax + 5e4, 0.0, *BODY) == math.inf
    for x, y in ((math.nan, 0.0), (0.0, math.inf)):
        with pytest.raises(ValueError, match="not finite"):
            world.box_clearance(x, y, 0.0, *BODY)


def test_equal_distances_pick_the_first_segment_listed() -> None:
    # Two copies of one wall, the second reversed: the reference keeps the first on a tie.
    wall = np.array([[1000.0, -500.0, 1000.0, 500.0], [1000.0, 500.0, 1000.0, -500.0]])
    world = World("twin", wall, np.zeros((0, 4)))
    got = world.raycast_hits(np.array([[0.0, 0.0]]), np.array([0.2]), 5000.0)
    want = reference_of(world).raycast_hits(np.array([[0.0, 0.0]]), np.array([0.2]), 5000.0)
    assert got[0][0] == want[0][0] and got[1][0] == want[1][0]


def test_every_segment_is_listed_by_the_cells_it_crosses() -> None:
    world = dense_point_map()
    grid = SegmentGrid(world.segments, 100.0)
    rng = np.random.default_rng(9)
    for i in rng.integers(0, len(world.segments), 300).tolist():
        x1, y1, x2, y2 = world.segments[i]
        for t in (0.0, 0.37, 1.0):
            px, py = x1 + t * (x2 - x1), y1 + t * (y2 - y1)
            assert i in grid.in_box(px, py, px, py)


def test_the_walk_visits_the_cells_along_the_ray() -> None:
    grid = SegmentGrid(np.array([[0.0, 0.0, 1000.0, 1000.0]]), 100.0)
    keys = [k for k, _ in grid.ray_cells(50.0, 50.0, 1.0, 0.0, 300.0)]
    row = (50.0 - grid.y0) // 100.0
    cols = [(k - row * grid.ncols) for k in keys]
    assert cols == list(range(int((50.0 - grid.x0) // 100.0), int(cols[0]) + len(cols)))
    assert len(keys) == 4  # the cell of the origin and three more up to 300 mm


@pytest.mark.skipif(not _RAYCAST.in_use,
                    reason="the C walk is not in use (P2DX_PURE_PYTHON=1 or not built)")
def test_the_reference_world_answers_the_emulators_queries_by_brute_force(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The emulator's sonar and truth-row clearance use a world's C shortcuts when it hands
    them out; the brute-force world hands out none, so its own slow answers are the ones
    measured (and the bench's brute-force row stays brute force)."""
    from p2dx_bridge.params import params_for
    from sim_device.robot import DiffDriveRobot
    from sim_device.sonar import SonarArray

    world = load_world("office")
    ref = reference_of(world)
    assert world.sonar_caster() is not None and world.clearance_search() is not None
    assert ref.sonar_caster() is None and ref.clearance_search() is None
    assert ref.sonar_ranges(0.0, 0.0, 0.0, [(0.0, 0.0, 0.0)], [0], 5000.0, 100.0) is None
    calls = {"cast": 0, "clearance": 0}
    cast, clearance = ReferenceWorld.cast_ray, ReferenceWorld.box_clearance

    def counted_cast(self: ReferenceWorld, *args: float) -> tuple[float, float]:
        calls["cast"] += 1
        return cast(self, *args)

    def counted_clearance(self: ReferenceWorld, *args: float, **kw: float | None) -> float:
        calls["clearance"] += 1
        return clearance(self, *args, **kw)

    monkeypatch.setattr(ReferenceWorld, "cast_ray", counted_cast)
    monkeypatch.setattr(ReferenceWorld, "box_clearance", counted_clearance)
    x, y, th = world.start
    robot = DiffDriveRobot(pose=(x, y, th))
    assert robot.clearance_mm(ref) == pytest.approx(robot.clearance_mm(world), abs=1e-6)
    assert calls["clearance"] == 1
    mounts = [(p.x_mm, p.y_mm, p.th_deg) for p in params_for("p2dx").sonar_poses]
    poses = [(x, y, th)] * 10
    # one ray per reading (the emulator's default model): the case the C caster would take
    fired = SonarArray(mounts, model="single").advance_steps(0.0, 0.01, poses, ref)
    assert fired and calls["cast"] == sum(len(r) for _, _, r in fired)
    indexed = SonarArray(mounts, model="single").advance_steps(0.0, 0.01, poses, world)
    assert [[d for d, _ in r] for _, _, r in fired] == [[d for d, _ in r] for _, _, r in indexed]
    assert [r for _, _, rs in fired for _, r in rs] == pytest.approx(
        [r for _, _, rs in indexed for _, r in rs], abs=1e-6)
