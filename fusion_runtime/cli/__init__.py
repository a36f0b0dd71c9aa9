"""The `p2dx` command: one module per group of subcommands; nothing imports this package."""
