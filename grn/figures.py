"""Figures for the PNG commands (``grn plot``, ``grn proteins ... --png``): a ``matplotlib.figure.Figure`` on
its own Agg canvas, so pyplot's global state and backend are untouched. matplotlib (the optional ``[plot]``
extra) is imported on the first figure; without it :func:`figure` raises ImportError."""
from __future__ import annotations

from pathlib import Path

__all__ = ["figure", "save_png"]


def figure(figsize: tuple[float, float]):
    """A new Figure of ``figsize`` inches at 100 dpi, drawn by an Agg canvas."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=figsize, dpi=100)
    FigureCanvasAgg(fig)
    return fig


def save_png(fig, path: str | Path) -> Path:
    """Write ``fig`` as PNG, cropped to what is drawn; returns the path."""
    fig.savefig(path, format="png", bbox_inches="tight")
    return Path(path)
