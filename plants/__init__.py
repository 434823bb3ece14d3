"""The controlled systems: pole balancing, acrobot, mountain car, activation patterns."""
from plants.numba_cache import configure as _configure_numba_cache

_configure_numba_cache()
