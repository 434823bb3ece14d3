"""Genomes and the controllers they build: IMRO (§6), the RNN baseline (§4.6)."""
