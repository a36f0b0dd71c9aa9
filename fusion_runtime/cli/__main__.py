"""``python -m fusion_runtime.cli``: the same as the `p2dx` command."""

import sys

from fusion_runtime.cli.main import main

sys.exit(main())
