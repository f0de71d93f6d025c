"""``python -m sphere_mpc.link sitl|fly ...``: the link commands without the top-level CLI."""

import sys

from .cli import main

sys.exit(main())
