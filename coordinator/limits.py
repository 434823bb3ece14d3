"""What one client can make a coordinator hold (``grn coordinator --max-experiments / --max-work``), and how many
worker ids it remembers having refused: bounds, so that no peer of the bus can exhaust the coordinator."""
from __future__ import annotations

from collections import OrderedDict
from collections.abc import Iterator

MAX_EXPERIMENTS = 256      # experiments queued or running at once (the whole thesis is about 110 rows)
MAX_WORK = 10**9           # runs x budget.evaluations of one spec (the thesis's largest row asks 5e7)
REFUSED_WORKERS_KEPT = 1024   # worker ids whose dropped results were logged (the oldest forgotten first)


class SaidOnce:
    """Keys (worker ids) already logged once, the ``kept`` most recent of them: a flood of invented ids cannot
    grow it without limit (a forgotten one is logged again, once)."""

    def __init__(self, kept: int = REFUSED_WORKERS_KEPT) -> None:
        self.kept = kept
        self._keys: OrderedDict[str, None] = OrderedDict()

    def first(self, key: str) -> bool:
        """True the first time ``key`` is seen (or again after it was forgotten): say it now."""
        if key in self._keys:
            self._keys.move_to_end(key)
            return False
        self._keys[key] = None
        if len(self._keys) > self.kept:
            self._keys.popitem(last=False)
        return True

    def __len__(self) -> int:
        return len(self._keys)

    def __iter__(self) -> Iterator[str]:
        return iter(self._keys)
