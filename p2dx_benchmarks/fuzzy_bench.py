"""One cycle of fuzzy inference (R1..R4) with our ``FuzzyCovariances``
against simpful (Sugeno, same rules, same sets, AND = min) and scikit-fuzzy's control API.
Times are microseconds per evaluation of all four covariances; ratios are per round."""

from __future__ import annotations

import contextlib
import io
import math
import random
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from fusion_runtime.config import FuzzyConfig
from fusion_runtime.fusion.fuzzy import SETS, TABLE_1, TABLE_2, FuzzyCovariances
from p2dx_benchmarks.stats import ratio, summarize

__all__ = [
    "FuzzyBenchOptions",
    "build_simpful",
    "simpful_evaluate",
    "build_skfuzzy",
    "skfuzzy_evaluate",
    "random_inputs",
    "run_fuzzy_bench",
]

Inputs = tuple[float, float, float]
_OUTPUTS = ("R1", "R2", "R3", "R4")


@dataclass(frozen=True, slots=True)
class FuzzyBenchOptions:
    """Rounds and evaluations per round for each implementation; input range in mm."""

    rounds: int = 15
    ours_per_round: int = 2000
    simpful_per_round: int = 20
    skfuzzy_per_round: int = 3
    range_mm: tuple[float, float] = (100.0, 4000.0)
    universe_mm: float = 10000.0  # upper end of the antecedent universe (simpful, skfuzzy)
    seed: int = 7
    tolerance: float = 1e-9


def random_inputs(rng: random.Random, n: int, range_mm: tuple[float, float]) -> list[Inputs]:
    """``n`` random (d_min, d_l, d_r) triples, mm, uniform in ``range_mm``."""
    lo, hi = range_mm
    return [(rng.uniform(lo, hi), rng.uniform(lo, hi), rng.uniform(lo, hi)) for _ in range(n)]


def _set_shapes(bp: Sequence[float], top: float) -> list[tuple[str, str, tuple[float, ...]]]:
    """(term, 'trap'|'tri', params) of the Ruspini partition on breakpoints ``bp`` (mm)."""
    p0, p1, p2, p3, p4 = bp
    return [
        ("TS", "trap", (0.0, 0.0, p0, p1)),
        ("S", "tri", (p0, p1, p2)),
        ("M", "tri", (p1, p2, p3)),
        ("B", "tri", (p2, p3, p4)),
        ("TB", "trap", (p3, p4, top, top)),
    ]


def _rules() -> list[tuple[str, str, str, str, str]]:
    """(antecedent var 2, row set, column set, output, consequent set) for Tables 1 and 2."""
    rules = []
    for i, row_set in enumerate(SETS):
        for j, col_set in enumerate(SETS):
            rules.append(("dlr", row_set, col_set, "R1", TABLE_1[i][j]))
            for k, out in enumerate(("R2", "R3", "R4")):
                rules.append(("dside", row_set, col_set, out, TABLE_2[i][j][k]))
    return rules


def build_simpful(cfg: FuzzyConfig, universe_mm: float = 10000.0) -> Any:
    """A simpful ``FuzzySystem`` with the same rule base (Sugeno, AND = min, crisp singletons).

    Inputs: ``dmin`` = d_min, ``dlr`` = sqrt(d_l*d_r), ``dside`` = min(d_l, d_r), all mm.
    """
    from simpful import FuzzySystem, LinguisticVariable, TrapezoidFuzzySet, TriangleFuzzySet

    makers: dict[str, Callable[..., Any]] = {"trap": TrapezoidFuzzySet, "tri": TriangleFuzzySet}
    fs = FuzzySystem(show_banner=False, verbose=False)
    for name in ("dmin", "dlr", "dside"):
        sets = [makers[kind](*params, term=term)
                for term, kind, params in _set_shapes(cfg.breakpoints_mm, universe_mm)]
        fs.add_linguistic_variable(
            name, LinguisticVariable(sets, concept=name, universe_of_discourse=[0, universe_mm])
        )
    with contextlib.redirect_stdout(io.StringIO()):  # simpful prints its model type
        for term, value in zip(SETS, cfg.singletons, strict=False):
            fs.set_crisp_output_value(f"c_{term}", value)
    fs.add_rules([
        f"IF (dmin IS {a}) AND ({var} IS {b}) THEN ({out} IS c_{c})"
        for var, a, b, out, c in _rules()
    ])
    return fs


def _antecedents(d_min: float, d_l: float, d_r: float) -> tuple[float, float, float]:
    return d_min, math.sqrt(d_l * d_r), min(d_l, d_r)


def simpful_evaluate(fs: Any, d_min: float, d_l: float, d_r: float) -> tuple[float, ...]:
    """(R1..R4) from simpful for finite distances (mm)."""
    a, b, c = _antecedents(d_min, d_l, d_r)
    fs.set_variable("dmin", a)
    fs.set_variable("dlr", b)
    fs.set_variable("dside", c)
    out = fs.Sugeno_inference(list(_OUTPUTS))
    return tuple(float(out[k]) for k in _OUTPUTS)


def build_skfuzzy(cfg: FuzzyConfig, universe_mm: float = 10000.0, step_mm: float = 10.0) -> Any:
    """scikit-fuzzy ``ControlSystemSimulation`` of the same rules (centroid output, no cache).

    Consequents are narrow triangles around the singletons on a 0..1.1*max universe; its
    outputs differ from the fuzzy mean, so only its time is compared.
    """
    import numpy as np
    from skfuzzy import control as ctrl
    from skfuzzy import membership as mf

    grid = np.arange(0.0, universe_mm + step_mm, step_mm)
    ants = {name: ctrl.Antecedent(grid, name) for name in ("dmin", "dlr", "dside")}
    for ant in ants.values():
        for term, kind, params in _set_shapes(cfg.breakpoints_mm, universe_mm):
            ant[term] = (mf.trapmf(grid, list(params)) if kind == "trap"
                         else mf.trimf(grid, list(params)))
    top = cfg.singletons[-1] * 1.1
    out_grid = np.linspace(0.0, top, 1101)
    cons = {name: ctrl.Consequent(out_grid, name) for name in _OUTPUTS}
    width = top / 50.0
    for con in cons.values():
        for term, c in zip(SETS, cfg.singletons, strict=False):
            con[term] = mf.trimf(out_grid, [max(0.0, c - width), c, c + width])
    rules = [ctrl.Rule(ants["dmin"][a] & ants[var][b], cons[out][c])
             for var, a, b, out, c in _rules()]
    system = ctrl.ControlSystem(rules)
    return ctrl.ControlSystemSimulation(system, cache=False)


def skfuzzy_evaluate(sim: Any, d_min: float, d_l: float, d_r: float) -> tuple[float, ...]:
    """(R1..R4) by centroid from scikit-fuzzy for finite distances (mm)."""
    a, b, c = _antecedents(d_min, d_l, d_r)
    sim.input["dmin"] = a
    sim.input["dlr"] = b
    sim.input["dside"] = c
    sim.compute()
    return tuple(float(sim.output[k]) for k in _OUTPUTS)


def _time_per_eval_us(fn: Callable[[float, float, float], object], xs: Sequence[Inputs]) -> float:
    t0 = time.perf_counter_ns()
    for d_min, d_l, d_r in xs:
        fn(d_min, d_l, d_r)
    return (time.perf_counter_ns() - t0) / 1000.0 / max(len(xs), 1)


def run_fuzzy_bench(opts: FuzzyBenchOptions, cfg: FuzzyConfig | None = None) -> dict[str, Any]:
    """Measure the three implementations side by side; returns the figure dict (µs, ratios).

    Every evaluation gets a fresh random input; simpful's outputs are checked against ours
    (max absolute difference, must stay within ``opts.tolerance``).
    """
    cfg = cfg or FuzzyConfig()
    rng = random.Random(opts.seed)
    ours = FuzzyCovariances(cfg)
    sfs = build_simpful(cfg, opts.universe_mm)
    sks = build_skfuzzy(cfg, opts.universe_mm)
    t_ours: list[float] = []
    t_simp: list[float] = []
    t_sk: list[float] = []
    max_diff = 0.0
    checked = 0
    for _ in range(opts.rounds):
        xs = random_inputs(rng, opts.ours_per_round, opts.range_mm)
        t_ours.append(_time_per_eval_us(ours.evaluate, xs))
        xs_s = random_inputs(rng, opts.simpful_per_round, opts.range_mm)
        t_simp.append(_time_per_eval_us(lambda a, b, c: simpful_evaluate(sfs, a, b, c), xs_s))
        for x in xs_s:
            got = ours.evaluate(*x)
            ref = simpful_evaluate(sfs, *x)
            max_diff = max(max_diff, max(abs(g - r) for g, r in zip(got, ref, strict=False)))
            checked += 1
        xs_k = random_inputs(rng, opts.skfuzzy_per_round, opts.range_mm)
        t_sk.append(_time_per_eval_us(lambda a, b, c: skfuzzy_evaluate(sks, a, b, c), xs_k))
    return {
        "ours_us": summarize(t_ours, "us").as_dict(),
        "simpful_us": summarize(t_simp, "us").as_dict(),
        "skfuzzy_us": summarize(t_sk, "us").as_dict(),
        "ratio_simpful": ratio(t_simp, t_ours).as_dict(),
        "ratio_skfuzzy": ratio(t_sk, t_ours).as_dict(),
        "equivalence_checked": checked,
        "equivalence_max_abs_diff": max_diff,
        "equivalent": max_diff <= opts.tolerance,
        "targets": {"ratio_simpful": 200.0, "ratio_skfuzzy": 2000.0},
    }
