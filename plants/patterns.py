"""Developmental activation patterns (Fig. 6.5; Figs. 3.8-3.9, from Bentley 2004).

No inputs; one row per output gene, one column per developmental iteration ('+' = active).
Fitness = number of matching activations; success = every activation matches.

    pattern 1   B1 +-+-+        pattern 2   B1 +---+        pattern 3   B1 ----++++----++++
                B2 -+-+-                    B2 -+++-
"""
from __future__ import annotations

import numpy as np

PATTERNS: dict[int, tuple[str, ...]] = {
    1: ("+-+-+", "-+-+-"),
    2: ("+---+", "-+++-"),
    3: ("----++++----++++",),
}


def target(pattern: int) -> np.ndarray:
    """float64[n_outputs, length] of 0/1 activations."""
    rows = PATTERNS[pattern]
    return np.array([[1.0 if c == "+" else 0.0 for c in row] for row in rows])
