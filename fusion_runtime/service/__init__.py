"""`p2dx serve`: the robot service that stays up (modes, goals, teleop, motors, reconnects)."""
