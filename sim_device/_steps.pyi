"""Types of the C free steps (sim_device/_steps.c)."""

def free_steps(*args: object) -> tuple[int, float, float, float, float, float, float, float,
                                       float, float, float, float, float, float]: ...
