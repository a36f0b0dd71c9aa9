"""A client of ``p2dx serve`` over Zenoh (placeholder while the package is written)."""
