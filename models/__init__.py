"""Genomes and the controllers they build: IMRO (§6), the RNN baseline (§4.6)."""
from plants.numba_cache import configure as _configure_numba_cache

_configure_numba_cache()
