"""The base of every spec model: frozen, and unknown fields refused (a misspelt option is an error, never a
silently ignored setting). Plant modules define their ``[plant]`` models on it (plants/interface.py), and
protocol/spec.py the model, search and budget tables. Here, at the bottom of the layers, because the protocol
needs the plants' models and the plants need nothing of the protocol."""
from __future__ import annotations

from pydantic import BaseModel, ConfigDict


class FrozenSpec(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")
