"""Messages <-> bytes: msgpack with numpy arrays as ExtType, strict limits, no pickle (the only msgpack user).

Wire format: one msgpack map per message, the model's fields by name (``type`` and ``schema_version``
included). A numpy array, wherever it appears, is ``ExtType(1, msgpack([dtype, shape, data]))`` with
``dtype`` one of ``"float64"``, ``"int64"``, ``"bool"``, ``shape`` a list of ints and ``data`` the raw
little-endian C-order bytes. Nothing else is ever executed or imported while decoding.

:func:`decode` refuses, with a :class:`CodecError` saying what was wrong: non-msgpack or truncated data,
trailing bytes, too large messages or arrays, too deep nesting, an unknown ext code or dtype, a shape that
does not match the bytes, a schema version other than 1, an unknown or unexpected ``type``, and any
pydantic validation error (with the field path). Limits are module constants read at call time and can be
overridden per call by keyword.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial
from typing import Any, TypeVar, overload

import msgpack
import numpy as np
from pydantic import ValidationError

from .messages import MESSAGE_TYPES, SCHEMA_VERSION, Message, format_validation_error

__all__ = ["encode", "decode", "CodecError", "MAX_MESSAGE_BYTES", "MAX_ARRAY_ELEMENTS", "MAX_NDIM", "MAX_DEPTH",
           "ARRAY_EXT_CODE", "DTYPES"]

MAX_MESSAGE_BYTES = 64 * 1024 * 1024  # encoded size of one message
MAX_ARRAY_ELEMENTS = 16 * 1024 * 1024  # elements of one array
MAX_NDIM = 4  # dimensions of one array
MAX_DEPTH = 32  # nesting of maps/lists, the message itself being depth 1
ARRAY_EXT_CODE = 1
DTYPES: dict[str, np.dtype] = {"float64": np.dtype("<f8"), "int64": np.dtype("<i8"), "bool": np.dtype("|b1")}
"""Allowed array dtypes: wire name -> wire (little-endian) dtype."""

_CLASSES = tuple(MESSAGE_TYPES.values())
_ALLOWED = ", ".join(DTYPES)
M = TypeVar("M")


def _short(value: Any, limit: int = 60) -> str:
    """repr(value), cut to ``limit`` characters (hostile input must not flood an error message)."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


class CodecError(ValueError):
    """Bytes that are not a valid message (or a message that cannot be encoded); the text says why.

    ``field`` is the dotted path of the first offending field when pydantic validation failed, else None.
    """

    def __init__(self, reason: str, field: str | None = None) -> None:
        super().__init__(reason)
        self.field = field


@dataclass(frozen=True, slots=True)
class _Limits:
    message_bytes: int
    array_elements: int
    ndim: int
    depth: int


def _limits(max_message_bytes: int | None, max_array_elements: int | None, max_ndim: int | None,
            max_depth: int | None) -> _Limits:
    lim = _Limits(MAX_MESSAGE_BYTES if max_message_bytes is None else max_message_bytes,
                  MAX_ARRAY_ELEMENTS if max_array_elements is None else max_array_elements,
                  MAX_NDIM if max_ndim is None else max_ndim,
                  MAX_DEPTH if max_depth is None else max_depth)
    for name in ("message_bytes", "array_elements", "ndim", "depth"):
        value = getattr(lim, name)
        if type(value) is not int or value < 1:
            raise ValueError(f"max_{name} must be an int >= 1, got {value!r}")
    return lim


_CONTAINERS = (dict, list, tuple)


def _check_depth(obj: Any, limit: int, leaves: tuple[type, ...] | None = None) -> None:
    """Raise CodecError if maps/lists nest deeper than ``limit``, or (if ``leaves`` is given) a value is of
    another type than a container or one of ``leaves``. Iterative: no recursion on hostile data. A container
    whose values are all leaves (a Result's per-row reasons) is checked by the set of its values' types, without
    a Python step per value."""
    stack = [(obj, 1)]
    while stack:
        node, depth = stack.pop()
        if isinstance(node, _CONTAINERS):
            if depth > limit:
                raise CodecError(f"nested deeper than {limit} levels")
            children = node.values() if isinstance(node, dict) else node
            if all(not issubclass(t, _CONTAINERS) and (leaves is None or issubclass(t, leaves))
                   for t in set(map(type, children))):
                continue
            stack.extend((child, depth + 1) for child in children)
        elif leaves is not None and not isinstance(node, leaves):
            raise CodecError(f"unsupported msgpack value of type {type(node).__name__}")


_LEAVES = (type(None), bool, int, float, str, bytes, np.ndarray)  # what decoding may produce (no Timestamp)


# ------------------------------------------------------------------------------------------------ encode


def _array_ext(arr: np.ndarray, lim: _Limits) -> msgpack.ExtType:
    dt = arr.dtype
    name = ("float64" if dt.kind == "f" and dt.itemsize == 8 else "int64" if dt.kind == "i" and dt.itemsize == 8
            else "bool" if dt.kind == "b" else None)
    if name is None:
        raise CodecError(f"array dtype {dt} not allowed (allowed: {_ALLOWED})")
    if arr.ndim > lim.ndim:
        raise CodecError(f"array has {arr.ndim} dimensions, more than the limit {lim.ndim}")
    if arr.size > lim.array_elements:
        raise CodecError(f"array too large: {arr.size} elements, more than the limit {lim.array_elements}")
    # msgpack of [name, shape, raw bytes], the data copied once (not by tobytes, then again by packb)
    data = np.ascontiguousarray(arr.astype(DTYPES[name], copy=False))
    n = data.nbytes
    head = _ARRAY_HEAD + msgpack.packb(name) + msgpack.packb(list(arr.shape))
    head += (b"\xc4" + n.to_bytes(1, "big") if n < 1 << 8 else b"\xc5" + n.to_bytes(2, "big") if n < 1 << 16
             else b"\xc6" + n.to_bytes(4, "big"))
    return msgpack.ExtType(ARRAY_EXT_CODE, b"".join((head, memoryview(data.reshape(-1).view(np.uint8)))))


_ARRAY_HEAD = b"\x93"   # msgpack fixarray of 3: [dtype, shape, data]


def _default(lim: _Limits, obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return _array_ext(obj, lim)
    if isinstance(obj, (np.bool_, np.integer, np.floating)):
        return obj.item()
    raise CodecError(f"cannot encode a value of type {type(obj).__name__}")


def encode(msg: Message, *, max_message_bytes: int | None = None, max_array_elements: int | None = None,
           max_ndim: int | None = None, max_depth: int | None = None) -> bytes:
    """Encode a message to msgpack bytes.

    Raises:
        TypeError: if ``msg`` is not one of the protocol.messages classes.
        CodecError: if the message holds a value that cannot travel (a dtype other than float64, int64, bool;
            an unknown type) or exceeds a limit (array size or ndim, nesting depth, encoded size).
    """
    if not isinstance(msg, _CLASSES):
        raise TypeError(f"expected a protocol message, got {type(msg).__name__}")
    lim = _limits(max_message_bytes, max_array_elements, max_ndim, max_depth)
    obj = msg.model_dump(mode="python")  # arrays stay (uncopied) arrays, handled by _default
    _check_depth(obj, lim.depth)
    try:
        data = msgpack.packb(obj, default=partial(_default, lim), use_bin_type=True)
    except CodecError:
        raise
    except (TypeError, ValueError, OverflowError) as exc:
        raise CodecError(f"cannot encode {msg.type}: {exc}") from exc
    if len(data) > lim.message_bytes:
        raise CodecError(f"message too large: {len(data)} bytes, more than the limit {lim.message_bytes}")
    return data


# ------------------------------------------------------------------------------------------------ decode


def _ext_hook(lim: _Limits, code: int, payload: bytes) -> np.ndarray:
    if code != ARRAY_EXT_CODE:
        raise CodecError(f"unknown ext type code {code} (only {ARRAY_EXT_CODE}, numpy array, is known)")
    try:
        parts = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except (ValueError, TypeError, OverflowError) as exc:
        raise CodecError(f"malformed array header: {exc}") from exc
    if not (isinstance(parts, list) and len(parts) == 3):
        raise CodecError("malformed array: expected [dtype, shape, data]")
    name, shape, raw = parts
    if not isinstance(name, str) or name not in DTYPES:
        raise CodecError(f"array dtype {_short(name)} not allowed (allowed: {_ALLOWED})")
    if not isinstance(shape, list) or not all(type(d) is int for d in shape):
        raise CodecError("malformed array: shape must be a list of ints")
    if len(shape) > lim.ndim:
        raise CodecError(f"array has {len(shape)} dimensions, more than the limit {lim.ndim}")
    if any(d < 0 for d in shape):
        raise CodecError(f"malformed array: negative dimension in shape {shape}")
    count = math.prod(shape) if all(d <= lim.array_elements for d in shape) else lim.array_elements + 1
    if count > lim.array_elements:
        raise CodecError(f"array too large: shape {shape}, more than the limit of {lim.array_elements} elements")
    if not isinstance(raw, bytes):
        raise CodecError("malformed array: data must be bytes")
    wire = DTYPES[name]
    if len(raw) != count * wire.itemsize:
        raise CodecError(f"array shape/bytes mismatch: shape {shape} of {name} needs {count * wire.itemsize} "
                         f"bytes, got {len(raw)}")
    flat = np.frombuffer(raw, dtype=wire)
    if name == "bool" and count and flat.view(np.uint8).max() > 1:
        raise CodecError("malformed array: bool bytes must be 0 or 1")
    return flat.reshape(shape).astype(np.dtype(name), order="C", copy=True)  # fresh, writable, native order


def _unpack(data: bytes | bytearray | memoryview, lim: _Limits) -> Any:
    try:
        # msgpack >= 1.1 has no max_buffer_size here: it bounds every str/bin/array/map/ext length by len(data),
        # which decode() has already checked against the message limit.
        return msgpack.unpackb(data, raw=False, strict_map_key=True, ext_hook=partial(_ext_hook, lim))
    except CodecError:
        raise
    except msgpack.ExtraData as exc:
        raise CodecError("trailing bytes after the message") from exc
    except msgpack.StackError as exc:
        raise CodecError("malformed msgpack: nested too deeply") from exc
    except UnicodeDecodeError as exc:
        raise CodecError(f"malformed msgpack: invalid UTF-8 string ({exc.reason})") from exc
    except (ValueError, TypeError, OverflowError) as exc:
        text = str(exc)
        if "incomplete input" in text:
            raise CodecError("truncated data: the message ends early") from exc
        if "exceeds max_" in text:  # a length header promising more than the bytes that are left
            raise CodecError(f"truncated data (or a corrupt length header): {text}") from exc
        raise CodecError(f"malformed msgpack: {text or type(exc).__name__}") from exc


@overload
def decode(data: bytes | bytearray | memoryview, expected: type[M], *, max_message_bytes: int | None = ...,
           max_array_elements: int | None = ..., max_ndim: int | None = ..., max_depth: int | None = ...) -> M: ...
@overload
def decode(data: bytes | bytearray | memoryview, expected: tuple[type, ...] | None = ..., *,
           max_message_bytes: int | None = ..., max_array_elements: int | None = ..., max_ndim: int | None = ...,
           max_depth: int | None = ...) -> Message: ...
def decode(data, expected=None, *, max_message_bytes=None, max_array_elements=None, max_ndim=None,
           max_depth=None):
    """Decode and validate one message; arrays come back as fresh, writable, C-contiguous numpy arrays.

    Args:
        data: the encoded message.
        expected: a message class or tuple of classes; any other type of message is refused.

    Raises:
        TypeError: if ``data`` is not bytes-like.
        CodecError: for anything wrong with the bytes or the message (the text says what, and which field).
    """
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise TypeError(f"expected bytes, got {type(data).__name__}")
    lim = _limits(max_message_bytes, max_array_elements, max_ndim, max_depth)
    size = memoryview(data).nbytes
    if size > lim.message_bytes:
        raise CodecError(f"message too large: {size} bytes, more than the limit {lim.message_bytes}")
    if size == 0:
        raise CodecError("truncated data: empty message")
    obj = _unpack(data, lim)
    _check_depth(obj, lim.depth, _LEAVES)
    if not isinstance(obj, dict):
        raise CodecError(f"a message must be a msgpack map, got {type(obj).__name__}")
    if "schema_version" not in obj:
        raise CodecError("missing schema_version")
    version = obj["schema_version"]
    if type(version) is not int or version != SCHEMA_VERSION:
        raise CodecError(f"unsupported schema version {_short(version)} (this codec speaks version "
                         f"{SCHEMA_VERSION})")
    tag = obj.get("type")
    cls = MESSAGE_TYPES.get(tag) if isinstance(tag, str) else None
    if cls is None:
        raise CodecError(f"unknown message type {_short(tag)}" if "type" in obj else "missing message type")
    if expected is not None:
        allowed = expected if isinstance(expected, tuple) else (expected,)
        if not issubclass(cls, allowed):
            names = ", ".join(getattr(c, "__name__", str(c)) for c in allowed)
            raise CodecError(f"unexpected message type {tag!r} (expected {names})")
    problem: tuple[str, str | None] | None = None
    try:
        return cls.model_validate(obj, strict=True)
    except ValidationError as exc:
        errors = exc.errors(include_url=False)
        field = ".".join(str(p) for p in errors[0]["loc"]) if errors else None
        problem = (f"invalid {tag}: {format_validation_error(exc)}", field or None)
        del errors  # the validators' exceptions would tie this frame in a reference cycle
    except (ValueError, TypeError) as exc:  # a validator that did not wrap its error
        problem = (f"invalid {tag}: {exc}", None)
    # raised outside the except block, without the chained exception: no frame <-> exception cycle keeps
    # the caller's objects (a Zenoh Query) alive until the cyclic GC runs
    raise CodecError(problem[0], field=problem[1])
