"""mjxsort: a JAX/MJX trainer for long-horizon robotic push sorting."""

__version__ = "0.1.0"
