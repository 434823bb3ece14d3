"""Defaults shared by the ``grn`` command and the Python library."""
from __future__ import annotations

import os

DEFAULT_DB = os.environ.get("GRN_DB", "results/grn.sqlite")   # the results database unless --db / db= says
