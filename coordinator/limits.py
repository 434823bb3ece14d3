"""What one client can make a coordinator hold (``grn coordinator --max-experiments / --max-work``), and how many
worker ids it remembers having refused: bounds, so that no peer of the bus can exhaust the coordinator."""
from __future__ import annotations

MAX_EXPERIMENTS = 256      # experiments queued or running at once (the whole thesis is about 110 rows)
MAX_WORK = 10**9           # runs x budget.evaluations of one spec (the thesis's largest row asks 5e7)
REFUSED_WORKERS_KEPT = 1024   # worker ids whose dropped results were logged (the oldest forgotten first)
