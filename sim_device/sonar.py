"""Sonar ring physics: ray casting against a World with Stage's two projection models
(``single``: one ray along each transducer axis, as AMRISim's Pioneer sonar; ``closest``: a
cone of rays, nearest hit wins, with optional AMRISim-style throwaway dropouts), the ARCOS
firing schedule (one disc per array every firing period, POLLING order, SONAR on/off) and the
per-SIP "new readings only" buffer. Ranges in mm, angles in degrees at the interface, time
in s."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from p2dx_maps.world import World
from sim_device.native import firings as _firings

__all__ = ["SonarArray", "Reading", "SONAR_MODELS"]

Reading = tuple[int, float]
"""(disc number 0-based, range mm); no echo = max_range_mm."""

SONAR_MODELS = ("single", "closest")
"""Projection models, named as Stage's ranger ``projection_type``."""

_ARRAY_SIZE = 8
_TIME_EPS = 1e-9


class SonarArray:
    """A set of sonar discs on a robot, fired array by array.

    poses: (x mm forward, y mm left, heading deg CCW) per disc, disc k = poses[k].
    model: ``"closest"`` (the default of this class) samples each cone by ``rays`` rays over
    [-half_angle_deg, +half_angle_deg] and the range is the nearest hit; if the hits of one
    cone spread by >= throwaway_thresh_mm (farthest - nearest), the reading is dropped (no
    echo) with probability throwaway_prob, Stage's ``enable_throwaway`` idea (AMRISim's
    commented-out Pioneer settings: 400 mm, 0.8). ``"single"`` casts one ray along each disc
    axis (``rays`` and ``half_angle_deg`` unused), Stage's ``projection_type "single"`` that
    AMRISim uses for every Pioneer; the emulator defaults to it. A ray whose incidence angle
    (to the surface normal) exceeds
    specular_angle_deg is lost with probability specular_miss_prob. Readings below
    min_range_mm are clamped up to it; no echo gives max_range_mm (the device encodes it
    as the largest raw range). Noise: gaussian, noise_std_mm, from rng.
    Timing: array i fires its next disc at t0 + i * stagger_s + k * firing_period_s,
    k = 0, 1, ...; advance(t) takes the firings strictly before t, so consecutive 100 ms
    windows hold 3+3 then 2+2 readings with stagger 0 (all arrays simultaneously, as ARCOS
    does) and exactly 3+2 / 2+3 with stagger_s = firing_period_s / 2. ``sequence`` is
    one firing order (0-based discs) per array; default: discs in blocks of 8 (front
    0..7, rear 8..15 for a P2DX).
    """

    def __init__(self, poses: Sequence[tuple[float, float, float]], *,
                 half_angle_deg: float = 15.0, rays: int = 5, min_range_mm: float = 100.0,
                 max_range_mm: float = 5000.0, noise_std_mm: float = 0.0,
                 specular_miss_prob: float = 0.0, specular_angle_deg: float = 60.0,
                 firing_period_s: float = 0.04, stagger_s: float = 0.0,
                 sequence: list[list[int]] | None = None,
                 rng: np.random.Generator | None = None, t0_s: float = 0.0,
                 model: str = "closest", throwaway_prob: float = 0.0,
                 throwaway_thresh_mm: float = 400.0) -> None:
        if not poses:
            raise ValueError("SonarArray needs at least one disc pose")
        if rays < 1 or firing_period_s <= 0 or max_range_mm <= min_range_mm:
            raise ValueError("need rays >= 1, firing_period_s > 0, max_range > min_range")
        if model not in SONAR_MODELS:
            raise ValueError(f"sonar model must be one of {', '.join(SONAR_MODELS)}, got {model!r}")
        if not 0.0 <= throwaway_prob <= 1.0 or throwaway_thresh_mm < 0.0:
            raise ValueError("need 0 <= throwaway_prob <= 1 and throwaway_thresh_mm >= 0")
        self._pose = np.array(poses, dtype=np.float64).reshape(-1, 3)
        self.n_discs = len(self._pose)
        # per disc (x mm, y mm, heading rad) as Python floats, for the per-ray loop
        self._mount = list(zip(self._pose[:, 0].tolist(), self._pose[:, 1].tolist(),
                               np.radians(self._pose[:, 2]).tolist(), strict=True))
        self.model = model
        self.throwaway_prob = float(throwaway_prob) if model == "closest" else 0.0
        self.throwaway_thresh_mm = float(throwaway_thresh_mm)
        cone = model == "closest" and rays > 1
        self._offsets = np.radians(np.linspace(-half_angle_deg, half_angle_deg, rays)
                                   if cone else np.zeros(1))
        self._offset_list: list[float] = self._offsets.tolist()
        self.min_range_mm = float(min_range_mm)
        self.max_range_mm = float(max_range_mm)
        self.noise_std_mm = float(noise_std_mm)
        self.specular_miss_prob = float(specular_miss_prob)
        self._cos_specular = math.cos(math.radians(specular_angle_deg))
        self.firing_period_s = float(firing_period_s)
        self.stagger_s = float(stagger_s)
        self._rng = rng if rng is not None else np.random.default_rng(0)
        self.enabled = True
        default = [list(range(i, min(i + _ARRAY_SIZE, self.n_discs)))
                   for i in range(0, self.n_discs, _ARRAY_SIZE)]
        self._n_arrays = len(default)
        self._sequence: list[list[int]] = default
        self.set_sequence_lists(sequence if sequence is not None else default)
        # readings since the last take_new, in firing order (a disc may fire twice)
        self._pending: list[Reading] = []
        # more than this many untaken readings are folded to the latest per disc
        self._pending_cap = 4 * self.n_discs
        # (world, its C caster or None) of the last block: see advance_steps
        self._caster: tuple[World, Callable[..., list[float]] | None] | None = None
        self.reset(t0_s)

    # ----------------------------------------------------------------- configuration
    def reset(self, t0_s: float) -> None:
        """Restart the firing schedule at t0_s (e.g. at OPEN) and drop pending readings."""
        self._t0 = float(t0_s)
        # each array's first firing time (s), as t0 + a * stagger_s
        self._bases = [self._t0 + a * self.stagger_s for a in range(self._n_arrays)]
        self._k = [0] * self._n_arrays
        self._pos = [0] * self._n_arrays
        self._pending = []
        self._quiet_until = -math.inf  # advance() before this time (s) fires nothing

    @property
    def quiet_until(self) -> float:
        """:meth:`advance` at a time (s) before this one fires nothing and returns []."""
        return self._quiet_until

    def set_sequence_lists(self, sequence: list[list[int]]) -> None:
        """Firing order per array, 0-based disc numbers; an empty list silences an array."""
        if len(sequence) > self._n_arrays:
            raise ValueError(f"{len(sequence)} sequences for {self._n_arrays} arrays")
        for seq in sequence:
            for d in seq:
                if not 0 <= d < self.n_discs:
                    raise ValueError(f"disc {d} out of range 0..{self.n_discs - 1}")
        padded = [list(s) for s in sequence] + [[] for _ in range(self._n_arrays - len(sequence))]
        self._sequence = padded
        longest = max((len(s) for s in padded), default=0)
        self._polling = bytes(s[k] + 1 for k in range(longest) for s in padded if k < len(s))
        self._pos = [0] * self._n_arrays

    def set_sequence(self, discs_1based: bytes) -> None:
        """POLLING: the firing order as 1-based disc numbers; each array fires its own discs
        (disc // 8) in the order given; empty = all sonar silent. Unknown numbers are
        ignored."""
        per_array: list[list[int]] = [[] for _ in range(self._n_arrays)]
        for b in discs_1based:
            d = b - 1
            if 0 <= d < self.n_discs:
                per_array[d // _ARRAY_SIZE].append(d)
        self.set_sequence_lists(per_array)
        self._polling = bytes(b for b in discs_1based if 0 < b <= self.n_discs)

    @property
    def sequence_1based(self) -> bytes:
        """The firing order as POLLING would give it (1-based discs, interleaved by array
        for set_sequence_lists orders)."""
        return self._polling

    @property
    def sequence(self) -> list[list[int]]:
        """Current firing order per array (0-based discs)."""
        return [list(s) for s in self._sequence]

    # ------------------------------------------------------------------ measuring
    def measure(self, discs: Sequence[int], pose: tuple[float, float, float],
                world: World) -> list[float]:
        """Ranges (mm) of the given discs with the robot at pose (x mm, y mm, th rad)."""
        if len(discs) == 0:
            return []
        x, y, th = pose
        ideal = self._one_exact_ray()
        if ideal and self._offset_list[0] == 0.0:
            # every ray in C at once when the world can (the same bits as the loop below)
            ranges = world.sonar_ranges(x, y, th, self._mount, list(discs), self.max_range_mm,
                                        self.min_range_mm)
            if ranges is not None:
                return ranges
        c, s = math.cos(th), math.sin(th)
        cast = world.cast_ray
        max_range = self.max_range_mm
        hits: list[tuple[float, float]] = []
        for d in discs:
            px, py, mount_rad = self._mount[d]
            ox = x + c * px - s * py
            oy = y + s * px + c * py
            heading = th + mount_rad
            for off in self._offset_list:
                a = heading + off
                hits.append(cast(ox, oy, math.cos(a), math.sin(a), max_range))
        if ideal:
            lo = self.min_range_mm
            return [min(max(r, lo), max_range) if r != math.inf else max_range for r, _ in hits]
        return self._random_readings(len(discs), hits)

    def _one_exact_ray(self) -> bool:
        """True when a reading is one ray per disc with nothing random in it."""
        return (self.specular_miss_prob <= 0.0 and self.throwaway_prob <= 0.0
                and self.noise_std_mm <= 0.0 and len(self._offset_list) == 1)

    def _ideal_axis(self) -> bool:
        """True when that ray runs along the disc's axis: the case the world's C caster
        measures whole firings of."""
        return self._one_exact_ray() and self._offset_list[0] == 0.0

    def _random_readings(self, n_discs: int, hits: list[tuple[float, float]]) -> list[float]:
        """Ranges (mm) of n_discs discs from their rays' (distance, |cos incidence|), with
        specular loss, cone throwaway and noise drawn in that order."""
        dist = np.array([h[0] for h in hits])
        cos_inc = np.array([h[1] for h in hits])
        nr = self._offsets.size
        if self.specular_miss_prob > 0.0:
            grazing = (cos_inc < self._cos_specular) & np.isfinite(dist)
            lost = grazing & (self._rng.random(dist.size) < self.specular_miss_prob)
            dist = np.where(lost, np.inf, dist)
        per_disc = dist.reshape(n_discs, nr)
        ranges = per_disc.min(axis=1)
        echo = np.isfinite(ranges)
        if self.throwaway_prob > 0.0 and nr > 1:
            hit = np.isfinite(per_disc)
            far = np.where(hit, per_disc, -np.inf).max(axis=1)
            spread = np.where(echo, far - ranges, 0.0)
            thrown = (spread >= self.throwaway_thresh_mm) & echo
            thrown &= self._rng.random(n_discs) < self.throwaway_prob
            echo &= ~thrown
        if self.noise_std_mm > 0.0:
            ranges = ranges + self._rng.normal(0.0, self.noise_std_mm, ranges.size)
        ranges = np.clip(ranges, self.min_range_mm, self.max_range_mm)
        return [float(r) if e else self.max_range_mm for r, e in zip(ranges, echo, strict=True)]

    def advance(self, t_s: float, pose: tuple[float, float, float],
                world: World) -> list[Reading]:
        """Fire every disc whose firing time is < t_s (all measured at ``pose``) and return
        the new readings in firing order; they are also kept for ``take_new``. While
        disabled the schedule runs on silently. A long gap fires at most one round of each
        array's sequence (older firings would be overwritten anyway)."""
        if t_s < self._quiet_until:
            return []
        discs = self._due(t_s)
        return self._fire(discs, pose, world) if discs else []

    def advance_steps(self, t_s: float, dt_s: float, poses: Sequence[tuple[float, float, float]],
                      world: World) -> list[tuple[float, tuple[float, float, float],
                                                  list[Reading]]]:
        """:meth:`advance` at each step of a block, the same as calling it at t_s + dt_s,
        t_s + 2 dt_s, ... (the times accumulated by addition) with the pose after each step
        (``poses``, one per step); returns (time, pose, readings) of the steps that fired.
        The schedule runs in C when the extension is built (the same discs at the same
        steps), else step by step."""
        out: list[tuple[float, tuple[float, float, float], list[Reading]]] = []
        if _firings is not None:
            fired, self._quiet_until = _firings(t_s, dt_s, len(poses), self._bases, self._k,
                                                self._pos, self._sequence, self.firing_period_s,
                                                self.enabled, self._quiet_until)
            if not fired:
                return out
            caster = self._caster
            if caster is None or caster[0] is not world:
                # the world's C caster, when a firing is one ray per disc: the same each block
                caster = self._caster = (world, world.sonar_caster() if self._ideal_axis()
                                         else None)
            # with the caster, each firing's rays in one call to it, as measure() would make it
            cast, mount, hi, lo = caster[1], self._mount, self.max_range_mm, self.min_range_mm
            for step, t_k, discs in fired:
                pose = poses[step]
                ranges = (cast(pose[0], pose[1], pose[2], mount, discs, hi, lo)
                          if cast is not None else self.measure(discs, pose, world))
                out.append((t_k, pose, self._keep(discs, ranges)))
            return out
        t = t_s
        for pose in poses:
            t += dt_s
            if t < self._quiet_until:
                continue
            discs = self._due(t)
            if discs:
                out.append((t, pose, self._fire(discs, pose, world)))
        return out

    def _due(self, t_s: float) -> list[int]:
        """The discs whose firing time is < t_s, in firing order (time, array, disc); moves
        the schedule past them and sets the quiet time."""
        fired: list[tuple[float, int, int]] = []  # (time, array, disc)
        period = self.firing_period_s
        ks, positions, sequences = self._k, self._pos, self._sequence
        on = self.enabled
        # A time up to which no array's next firing is due, so that advance() before it can
        # return at once: firing k of an array is due once (t - base) / period - _TIME_EPS
        # exceeds k, so a step that lands on the firing time itself fires nothing; the bound
        # sits 1e-10 periods after it, well inside that gap.
        bound = math.inf
        for a, base in enumerate(self._bases):
            k_a = ks[a]
            due = math.ceil((t_s - base) / period - _TIME_EPS)
            if due > k_a:
                seq = sequences[a]
                n_new = due - k_a
                if on and seq:
                    n_seq = len(seq)
                    pos_a = positions[a]
                    for k in range(k_a + max(0, n_new - n_seq), due):
                        fired.append((base + k * period, a, seq[(pos_a + (k - k_a)) % n_seq]))
                    positions[a] = (pos_a + n_new) % n_seq
                ks[a] = k_a = due
            nxt = base + (k_a + 0.1 * _TIME_EPS) * period
            if nxt < bound:
                bound = nxt
        self._quiet_until = bound
        if len(fired) > 1:
            fired.sort()
        return [d for _, _, d in fired]

    def _fire(self, discs: list[int], pose: tuple[float, float, float],
              world: World) -> list[Reading]:
        """Measure ``discs`` at ``pose`` and keep the readings for ``take_new``."""
        return self._keep(discs, self.measure(discs, pose, world))

    def _keep(self, discs: list[int], ranges: list[float]) -> list[Reading]:
        """The readings (disc, range mm) of one firing, kept for ``take_new``; a long untaken
        list is folded to the latest reading per disc."""
        readings = list(zip(discs, ranges, strict=True))
        self._pending.extend(readings)
        if len(self._pending) > self._pending_cap:
            self._pending = self.take_new()
        return readings

    def take_new(self) -> list[Reading]:
        """Readings since the previous take, the latest per disc, oldest first."""
        items = self._pending
        self._pending = []
        if len(dict(items)) == len(items):  # each disc fired once
            return items
        latest: dict[int, float] = {}
        for disc, rng_mm in items:  # a disc's latest reading, where it last fired
            latest.pop(disc, None)
            latest[disc] = rng_mm
        return list(latest.items())
