"""Types of the emulator block's bookkeeping in C (sim_device/_block.c)."""

def event_steps(t: float, session_t: float, dt: float, max_steps: int, next_sip: float,
                horizon: float, quiet_from: float, watchdog_s: float, /
                ) -> tuple[int, float, float]: ...
def firings(t: float, dt: float, steps: int, bases: list[float], ks: list[int],
            positions: list[int], sequences: list[list[int]], period: float, enabled: bool,
            quiet_until: float, /) -> tuple[list[tuple[int, float, list[int]]], float]: ...
