"""sphere-mpc: model-predictive attitude control of spherical quadrotors."""

__version__ = "0.1.0"

from . import compiled_cache as _compiled_cache  # noqa: E402

# before any compiled module loads a cache: numba itself does not notice edits to the modules a compiled
# function calls into (see compiled_cache)
_compiled_cache.refresh()
