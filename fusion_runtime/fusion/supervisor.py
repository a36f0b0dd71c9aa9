"""The energy supervisor: navigation phases, gradual/abrupt growth, eliminations (R = inf).

Theory of operation, once per cycle with each controller's energy V_i and in-context flag:
* The first cycle after construction/reset only records energies (phase 0).
* dV_i = V_i - V_i(previous cycle). A controller entering context is compared with 0 (a
  sudden new energy is a new objective), and its growth filter starts fresh.
* abrupt_i: absolute mode dV_i > abrupt_delta; relative mode dV_i > abrupt_ratio*V_prev and
  dV_i > growth_eps. Any abrupt growth starts a new navigation phase: phase += 1, sticky
  eliminations and all growth counters are cleared.
* gradual_i: for gradual_cycles consecutive cycles dV_i > 0, not abrupt, and the low-passed dV_i
  (EMA with lowpass_alpha) exceeds growth_eps: a trend, not a blip; noise that changes sign
  resets the count, and tiny sustained drifts stay under growth_eps.
* The total energy is the sum over the active set (in context, not eliminated); its change is
  summed over the controllers active in both cycles, filtered the same way. When the TOTAL grows
  gradually, each controller that grows gradually is eliminated until the next phase.
* Out-of-context controllers are eliminated for the cycle only (not sticky).
* Controllers listed in ``never_eliminate`` (default: goal) are never eliminated.
* ``new_phase()`` starts a phase from outside (a mission's next waypoint, a new objective for
  R2): phase += 1, no history, no sticky eliminations; the next cycle only records energies
  and reports the phase change.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from fusion_runtime.fusion.settings import SupervisorConfig
from p2dx_records import quick_init

__all__ = ["SupervisorDecision", "Supervisor"]


@quick_init
@dataclass(frozen=True, slots=True)
class SupervisorDecision:
    """Outcome of one supervisor cycle; ``total_energy`` is summed over the active set."""

    phase: int
    phase_changed: bool
    eliminated: frozenset[str]
    reasons: tuple[str, ...]
    total_energy: float = 0.0


class _Growth:
    """Low-passed growth detector for one energy signal."""

    __slots__ = ("ema", "count")

    def __init__(self) -> None:
        self.ema = 0.0
        self.count = 0

    def reset(self) -> None:
        self.ema = 0.0
        self.count = 0

    def feed(self, dv: float, alpha: float, eps: float, abrupt: bool) -> int:
        self.ema += alpha * (dv - self.ema)
        self.count = self.count + 1 if (self.ema > eps and dv > 0.0 and not abrupt) else 0
        return self.count


class Supervisor:
    """Stateful supervisor over a fixed list of controller names."""

    __slots__ = (
        "_cfg", "_names", "_protected", "_prev", "_growth", "_total", "_sticky", "_started",
        "_pending", "phase",
    )

    def __init__(self, cfg: SupervisorConfig, names: Sequence[str]) -> None:
        self._cfg = cfg
        self._names = tuple(names)
        self._protected = frozenset(cfg.never_eliminate)
        self._prev: list[float | None] = [None] * len(self._names)
        self._growth = [_Growth() for _ in self._names]
        self._total = _Growth()
        self._sticky: set[str] = set()
        self._started = False
        self._pending = False
        self.phase = 0

    def _forget(self) -> None:
        self._prev = [None] * len(self._names)
        for g in self._growth:
            g.reset()
        self._total.reset()
        self._sticky.clear()
        self._started = False

    def reset(self) -> None:
        """Back to phase 0 with no history."""
        self._forget()
        self._pending = False
        self.phase = 0

    def new_phase(self) -> None:
        """Start the next phase with no history (energies of the next cycle are only recorded)."""
        self._forget()
        self._pending = True
        self.phase += 1

    def _abrupt(self, dv: float, prev: float) -> bool:
        cfg = self._cfg
        if cfg.abrupt_mode == "absolute":
            return dv > cfg.abrupt_delta
        return dv > cfg.growth_eps and dv > cfg.abrupt_ratio * prev

    def update(self, energies: Sequence[float], in_context: Sequence[bool]) -> SupervisorDecision:
        """Feed this cycle's energies and context flags (same order as ``names``)."""
        cfg = self._cfg
        alpha, eps, n_grad = cfg.lowpass_alpha, cfg.growth_eps, cfg.gradual_cycles
        names = self._names
        reasons: list[str] = []
        counts = [0] * len(names)
        dvs: list[float | None] = [None] * len(names)
        abrupt_any = False
        for k, name in enumerate(names):
            v = energies[k]
            prev = self._prev[k]
            if not in_context[k]:
                self._prev[k] = None
                self._growth[k].reset()
                continue
            entering = prev is None
            base = 0.0 if prev is None else prev
            dv = v - base
            abrupt = self._started and self._abrupt(dv, base)
            if abrupt:
                abrupt_any = True
                reasons.append(f"abrupt:{name}")
            if entering:
                self._growth[k].reset()
            else:
                counts[k] = self._growth[k].feed(dv, alpha, eps, abrupt)
                dvs[k] = dv
            self._prev[k] = v

        self._started = True
        if abrupt_any:
            self.phase += 1
            self._sticky.clear()
            for g in self._growth:
                g.reset()
            self._total.reset()
        else:
            d_total = 0.0
            for k, name in enumerate(names):
                dv_k = dvs[k]
                if dv_k is not None and name not in self._sticky:
                    d_total += dv_k
            if self._total.feed(d_total, alpha, eps, False) >= n_grad:
                for k, name in enumerate(names):
                    if (counts[k] >= n_grad and name not in self._protected
                            and name not in self._sticky):
                        self._sticky.add(name)
                        reasons.append(f"gradual:{name}")

        eliminated = set(self._sticky)
        for k, name in enumerate(names):
            if not in_context[k] and name not in self._protected:
                eliminated.add(name)
                reasons.append(f"out_of_context:{name}")
        total = 0.0
        for k, name in enumerate(names):
            if name not in eliminated and in_context[k]:
                total += energies[k]
        changed = abrupt_any or self._pending
        if self._pending:
            reasons.append("new_phase")
            self._pending = False
        return SupervisorDecision(
            self.phase, changed, frozenset(eliminated), tuple(reasons), total
        )
