"""The messages exchanged on the bus (frozen pydantic v2 models, ``extra="forbid"``, schema version 1).

Every message carries ``schema_version`` (always 1 here) and a ``type`` tag; :data:`Message` is the union of
all of them, discriminated by ``type``. :mod:`protocol.codec` turns them into bytes and back.

Who sends what (keys in :mod:`protocol.keys`):

- client -> coordinator: SubmitRequest -> SubmitReply | ErrorReply; StatusRequest -> StatusReply | ErrorReply
- worker -> coordinator: PullRequest -> Batch | NoWork; Result -> Ack (a worker announces itself by a
  liveliness token)
- coordinator -> subscribers: Progress, Event

Arrays (``Batch.genomes`` ...) are numpy arrays of an exact dtype and number of dimensions; the models check
dtypes, shapes and that every per-genome array has the same length B. They are not copied (only made
C-contiguous if they are not), so do not mutate an array after putting it in a message.
"""
from __future__ import annotations

import math
from typing import Annotated, Any, Literal, Union

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PlainSerializer,
    PlainValidator,
    StringConstraints,
    TypeAdapter,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from .keys import ID_MAX_LENGTH, ID_PATTERN
from .spec import ExperimentSpec, ModelSpec, PlantSpec

__all__ = [
    "SCHEMA_VERSION", "Message", "MESSAGE_TYPES", "Id",
    "SubmitRequest", "SubmitReply", "StatusRequest", "StatusReply", "ExperimentStatus",
    "PullRequest", "Batch", "NoWork", "Result", "Ack", "Progress", "Event", "ErrorReply",
    "format_validation_error",
]

SCHEMA_VERSION = 1
MAX_CAPACITY = 4096

Id = Annotated[str, StringConstraints(min_length=1, max_length=ID_MAX_LENGTH, pattern=f"^{ID_PATTERN}$")]
"""A key-safe id (experiment, worker, batch): 1-128 characters of a-z, 0-9, '-', '_'."""
Count = Annotated[int, Field(ge=0, lt=2**63)]
FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]


def _array(dtype: type, ndim: int) -> Any:
    """An annotated numpy array field of exactly ``dtype`` (native byte order) and ``ndim`` dimensions."""
    want = np.dtype(dtype)

    def validate(value: Any) -> np.ndarray:
        if not isinstance(value, np.ndarray):
            raise ValueError(f"expected a numpy {want} array, got {type(value).__name__}")
        if value.dtype != want:
            raise ValueError(f"expected dtype {want}, got {value.dtype}")
        if value.ndim != ndim:
            raise ValueError(f"expected {ndim} dimension(s), got shape {value.shape}")
        return np.ascontiguousarray(value)

    # JSON (logs, debugging) gets nested lists; the wire format (protocol.codec) keeps the raw array.
    return Annotated[np.ndarray, PlainValidator(validate), PlainSerializer(lambda a: a.tolist(), when_used="json")]


F64Vector, F64Matrix, I64Vector = _array(np.float64, 1), _array(np.float64, 2), _array(np.int64, 1)


class _Message(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    schema_version: Literal[1] = SCHEMA_VERSION


class _ArrayMessage(_Message):
    """A message holding numpy arrays: equality compares arrays by dtype, shape and value (NaN == NaN)."""

    model_config = ConfigDict(arbitrary_types_allowed=True, ser_json_inf_nan="strings")

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        for name in type(self).model_fields:
            a, b = getattr(self, name), getattr(other, name)
            if isinstance(a, np.ndarray):
                if not (isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape
                        and np.array_equal(a, b, equal_nan=a.dtype.kind == "f")):
                    return False
            elif a != b:
                return False
        return True

    __hash__ = None  # type: ignore[assignment]  # arrays are mutable


def _rows(name: str, value: Any, info: ValidationInfo, against: str) -> None:
    """Raise unless ``value`` has as many rows as the already validated field ``against``."""
    ref = info.data.get(against)
    if ref is not None and len(value) != len(ref):
        raise ValueError(f"{name} has length {len(value)} but {against} has {len(ref)} (B must match)")


# --------------------------------------------------------------------------------------------- client


class SubmitRequest(_Message):
    """Client -> coordinator: start this experiment."""

    type: Literal["submit_request"] = "submit_request"
    spec: ExperimentSpec
    resume: bool = Field(False, description="keep the stored runs and checkpoints of an interrupted experiment")


class SubmitReply(_Message):
    """Coordinator -> client: the id of the accepted experiment."""

    type: Literal["submit_reply"] = "submit_reply"
    experiment: Id


class StatusRequest(_Message):
    """Client -> coordinator: the status of one experiment, or of all (``experiment=None``)."""

    type: Literal["status_request"] = "status_request"
    experiment: Id | None = None


class ExperimentStatus(BaseModel):
    """One experiment's state and counters (part of StatusReply)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    experiment: Id
    title: str = ""
    state: Literal["queued", "running", "done", "failed"]
    runs: int = Field(ge=1)
    runs_done: Count = 0
    solved: Count = Field(0, description="runs that reached success (finished or still running)")
    evaluations: Count = Field(0, description="evaluations so far, over all runs (stored ones included)")
    evaluations_left: Count = Field(0, description="at most this many more (the unfinished runs' budgets)")
    budget: Count = Field(0, description="evaluation budget of one run")
    rows_simulated: Count = Field(0, description="rows the workers evaluated since this coordinator started (a "
                                                 "known elite's fitness is reused, not simulated)")
    workers: Count = Field(0, description="workers currently evaluating its batches")

    @model_validator(mode="after")
    def _check(self) -> ExperimentStatus:
        if self.runs_done > self.runs or self.solved > self.runs:
            raise ValueError(f"runs_done ({self.runs_done}) and solved ({self.solved}) cannot exceed runs "
                             f"({self.runs})")
        return self


class StatusReply(_Message):
    """Coordinator -> client: the requested experiments' status."""

    type: Literal["status_reply"] = "status_reply"
    experiments: list[ExperimentStatus]
    refused_results: Count = Field(0, description="results dropped since the coordinator started: not from their "
                                                  "batch's lease holder (another worker id, an unknown batch)")
    bad_messages: Count = Field(0, description="undecodable or invalid messages since the coordinator started")


# --------------------------------------------------------------------------------------------- workers


class PullRequest(_Message):
    """Worker -> coordinator: give me up to ``capacity`` genomes to evaluate."""

    type: Literal["pull_request"] = "pull_request"
    worker: Id
    capacity: int = Field(ge=1, le=MAX_CAPACITY)
    # the results version of the worker's code (protocol.results_version): a coordinator leases only to workers of
    # its own, so that no experiment mixes results of two versions of the code
    results_version: Count


class Batch(_ArrayMessage):
    """Coordinator -> worker: evaluate B genomes of one generation of one run.

    ``plant``/``model`` are the JSON of the spec's parts; the worker validates them with :meth:`plant_spec`
    and :meth:`model_spec` (so a bad part is answered with a Result, not a dropped batch).

    Arrays (B >= 1 the same for all): ``genomes`` float64 [B, G], G >= 1 (may hold NaN/inf: the worker
    answers such a genome with fitness -inf); ``starts`` float64 [B, S], finite start states, S >= 0;
    ``indices`` int64 [B] >= 0, the evaluation indices (which seed each evaluation). ``seed`` is the
    experiment's seed: with ``run`` and ``indices`` it gives every evaluation its random stream
    (:func:`plants.registry.evaluation_seeds`). ``runs`` int64 [B] >= 0, if given, is the run of each row (a
    batch may gather several runs' rows of one experiment; ``run`` is then the first row's).
    ``kind`` "grid": the rows are generalisation-grid states of run ``run``'s final controller (§7.3, §7.4),
    rolled out for ``max_steps`` steps (the task's grid steps) with the random-stream seeds ``seeds`` int64
    [B] >= 0 (``seed + k`` for grid state k); both are given for a grid batch and only for one, whose rows
    belong to one run (no ``runs``).
    The batch must be answered within ``lease_s`` seconds, else it is re-issued.
    """

    type: Literal["batch"] = "batch"
    batch: Id
    experiment: Id
    run: Count
    generation: Count
    plant: dict[str, Any]
    model: dict[str, Any]
    genomes: F64Matrix
    starts: F64Matrix
    indices: I64Vector
    lease_s: float = Field(gt=0, allow_inf_nan=False)
    seed: int = Field(0, ge=0, lt=2**63)
    runs: I64Vector | None = None
    kind: Literal["evaluate", "grid"] = "evaluate"
    max_steps: int | None = Field(None, ge=1, lt=2**63)
    seeds: I64Vector | None = None

    @field_validator("genomes")
    @classmethod
    def _genomes(cls, v: np.ndarray) -> np.ndarray:
        if v.shape[0] < 1 or v.shape[1] < 1:
            raise ValueError(f"genomes must be [B >= 1, G >= 1], got shape {v.shape}")
        return v

    @field_validator("starts")
    @classmethod
    def _starts(cls, v: np.ndarray, info: ValidationInfo) -> np.ndarray:
        _rows("starts", v, info, "genomes")
        if not np.isfinite(v).all():
            raise ValueError("starts must be finite")
        return v

    @field_validator("indices")
    @classmethod
    def _indices(cls, v: np.ndarray, info: ValidationInfo) -> np.ndarray:
        _rows("indices", v, info, "genomes")
        if v.size and v.min() < 0:
            raise ValueError("indices must be >= 0")
        return v

    @field_validator("runs")
    @classmethod
    def _runs(cls, v: np.ndarray | None, info: ValidationInfo) -> np.ndarray | None:
        if v is not None:
            _rows("runs", v, info, "genomes")
            if v.size and v.min() < 0:
                raise ValueError("runs must be >= 0")
        return v

    @field_validator("seeds")
    @classmethod
    def _seeds(cls, v: np.ndarray | None, info: ValidationInfo) -> np.ndarray | None:
        if v is not None:
            _rows("seeds", v, info, "genomes")
            if v.size and v.min() < 0:
                raise ValueError("seeds must be >= 0")
        return v

    @model_validator(mode="after")
    def _grid(self) -> Batch:
        if self.kind == "grid":
            if self.max_steps is None or self.seeds is None:
                raise ValueError("a grid batch needs max_steps and seeds")
            if self.runs is not None:
                raise ValueError("a grid batch holds one run's rows (no runs)")
        elif self.max_steps is not None or self.seeds is not None:
            raise ValueError('max_steps and seeds are for kind "grid" only')
        return self

    @property
    def size(self) -> int:
        """B, the number of genomes."""
        return int(self.genomes.shape[0])

    def row_runs(self) -> np.ndarray:
        """int64 [B]: the run of every row."""
        return self.runs if self.runs is not None else np.full(self.size, self.run, dtype=np.int64)

    def plant_spec(self) -> PlantSpec:
        """The validated plant part. Raises pydantic.ValidationError naming the field."""
        return _PLANT.validate_python(self.plant)

    def model_spec(self) -> ModelSpec:
        """The validated model part. Raises pydantic.ValidationError naming the field."""
        return _MODEL.validate_python(self.model)


_PLANT: TypeAdapter = TypeAdapter(PlantSpec)   # type: ignore[arg-type]  # an Annotated union (pydantic >= 2.14)
_MODEL: TypeAdapter = TypeAdapter(ModelSpec)


class NoWork(_Message):
    """Coordinator -> worker: nothing to do now; ask again after ``retry_after_s`` seconds."""

    type: Literal["no_work"] = "no_work"
    retry_after_s: float = Field(ge=0, allow_inf_nan=False)


class Result(_ArrayMessage):
    """Worker -> coordinator: the evaluation of every genome of ``batch``, row i answering genome i, and, with
    ``next_capacity`` > 0, the worker's next pull (answered as a :class:`PullRequest` is, after the Ack).

    ``fitness`` float64 [B] (finite or -inf, never NaN); ``steps`` int64 [B] >= 0 (simulated steps);
    ``status`` int64 [B] (a worker status code per genome); ``reasons`` [B] (why a genome got -inf, or None).
    """

    type: Literal["result"] = "result"
    batch: Id
    worker: Id
    results_version: Count   # of the worker's code: a coordinator accepts results of its own version only
    fitness: F64Vector
    steps: I64Vector
    status: I64Vector
    reasons: list[str | None]
    # seconds the worker spent evaluating the batch (0 = not reported): the coordinator sizes batches from it
    compute_s: float = Field(default=0.0, ge=0.0, allow_inf_nan=False)
    # > 0: this result is also the worker's next pull, for up to this many genomes; the reply to it is then the
    # Ack followed by a Batch or a NoWork (one query per batch instead of two)
    next_capacity: int = Field(default=0, ge=0, le=MAX_CAPACITY)

    @field_validator("fitness")
    @classmethod
    def _fitness(cls, v: np.ndarray) -> np.ndarray:
        if v.shape[0] < 1:
            raise ValueError("fitness must have length B >= 1")
        if np.isnan(v).any() or np.isposinf(v).any():
            raise ValueError("fitness must be finite or -inf (NaN and +inf are not fitnesses)")
        return v

    @field_validator("steps")
    @classmethod
    def _steps(cls, v: np.ndarray, info: ValidationInfo) -> np.ndarray:
        _rows("steps", v, info, "fitness")
        if v.size and v.min() < 0:
            raise ValueError("steps must be >= 0")
        return v

    @field_validator("status", "reasons")
    @classmethod
    def _b(cls, v: Any, info: ValidationInfo) -> Any:
        _rows(info.field_name or "?", v, info, "fitness")
        return v


class Ack(_Message):
    """Coordinator -> worker: whether a Result was taken (a late duplicate is not: ``reason`` says why)."""

    type: Literal["ack"] = "ack"
    batch: Id
    accepted: bool
    reason: str | None = None


# --------------------------------------------------------------------------------------------- observers


class Progress(_Message):
    """Coordinator -> subscribers: one run finished a generation (``best_fitness`` may be -inf).

    In JSON, -inf is written as the string ``"-Infinity"`` (and read back).
    """

    model_config = ConfigDict(ser_json_inf_nan="strings")

    type: Literal["progress"] = "progress"
    experiment: Id
    run: Count
    generation: Count
    evaluations: Count
    best_fitness: float
    solved: bool
    layers: list[dict[str, Any]] = Field(default_factory=list, description="per ALPS layer summaries")

    @field_validator("best_fitness")
    @classmethod
    def _best(cls, v: float) -> float:
        if math.isnan(v) or v == math.inf:
            raise ValueError("best_fitness must be finite or -inf")
        return v


class Event(_Message):
    """Coordinator -> subscribers: something happened to an experiment or one of its runs."""

    type: Literal["event"] = "event"
    experiment: Id
    kind: Literal["run_solved", "run_done", "experiment_done", "experiment_failed"]
    run: Count | None = None
    data: dict[str, Any] = Field(default_factory=dict)


class ErrorReply(_Message):
    """Any reply that failed: a machine-readable ``code``, a human message, and the offending field if any."""

    type: Literal["error_reply"] = "error_reply"
    code: str = Field(min_length=1, max_length=64)
    message: str
    field: str | None = None

    @classmethod
    def from_validation_error(cls, exc: ValidationError, code: str = "invalid") -> ErrorReply:
        """An ErrorReply naming the first offending field of a pydantic ValidationError."""
        errors = exc.errors()
        loc = ".".join(str(p) for p in errors[0]["loc"]) if errors else ""
        return cls(code=code, message=format_validation_error(exc), field=loc or None)


def format_validation_error(exc: ValidationError, limit: int = 5) -> str:
    """``"field.path: message; ..."`` for the first ``limit`` errors of ``exc``."""
    errors = exc.errors(include_url=False)
    parts = [f"{'.'.join(str(p) for p in e['loc']) or '<message>'}: {e['msg']}" for e in errors[:limit]]
    if len(errors) > limit:
        parts.append(f"... {len(errors) - limit} more")
    return "; ".join(parts)


_ALL = (SubmitRequest, SubmitReply, StatusRequest, StatusReply, PullRequest, Batch, NoWork, Result,
        Ack, Progress, Event, ErrorReply)

Message = Annotated[Union[_ALL], Field(discriminator="type")]  # type: ignore[valid-type]
"""Any message, discriminated by its ``type`` tag."""

MESSAGE_TYPES: dict[str, type[_Message]] = {cls.model_fields["type"].default: cls for cls in _ALL}
"""``type`` tag -> message class."""
