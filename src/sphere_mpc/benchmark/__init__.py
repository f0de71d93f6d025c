"""``sphere-mpc bench``: a command (like ``experiments``), not a layer the package stands on; see :mod:`.bench`."""

from .bench import add_arguments, main, plot_bench, run_bench

__all__ = ["add_arguments", "main", "plot_bench", "run_bench"]
