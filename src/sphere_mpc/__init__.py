"""sphere-mpc: model-predictive attitude control of spherical quadrotors."""

__version__ = "0.1.0"
