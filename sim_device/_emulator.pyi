"""Types of the emulator's per-cycle bookkeeping in C (sim_device/_emulator.c)."""

def event_steps(t: float, session_t: float, dt: float, max_steps: int, next_sip: float,
                horizon: float, quiet_from: float, watchdog_s: float, /
                ) -> tuple[int, float, float]: ...
def firings(t: float, dt: float, steps: int, bases: list[float], ks: list[int],
            positions: list[int], sequences: list[list[int]], period: float, enabled: bool,
            quiet_until: float, /) -> tuple[list[tuple[int, float, list[int]]], float]: ...
def sip_values(x: float, y: float, th: float, left: float, right: float, t_s: float,
               dist_conv: float, vel_conv: float, diff_conv: float, range_conv: float,
               max_raw: int, readings: list[tuple[int, float]], last_ranges: list[float], /
               ) -> tuple[bool, int, int, int, int, int, int, int, list[tuple[int, int]]] | None: ...
