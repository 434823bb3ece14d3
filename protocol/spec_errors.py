"""Spec errors as lines a person can act on: ``spec.toml: model.mutaton_rate: unknown field (did you mean
mutation_rate?)``, one line per problem, naming the source, the field path (without pydantic's union tags) and
what would be accepted.

    try:
        spec = load_spec(path, assignments)
    except (ValueError, OSError) as exc:          # ValidationError and TOMLDecodeError are ValueErrors
        for line in format_errors(exc, path, assignments):
            print(line, file=sys.stderr)
"""
from __future__ import annotations

import difflib
import inspect
import json
import re
import tomllib
import typing
from collections.abc import Iterable, Sequence

from pydantic import BaseModel, ValidationError

from protocol.spec import ExperimentSpec

__all__ = ["format_errors", "field_path", "MAX_PROBLEMS"]

MAX_PROBLEMS = 10
"""At most this many problems are listed, then one line saying how many more there are."""

_BOUNDS = {"greater_than": (">", "gt"), "greater_than_equal": (">=", "ge"), "less_than": ("<", "lt"),
           "less_than_equal": ("<=", "le")}
_EXPECTED = {"int_parsing": "an integer", "int_type": "an integer", "int_from_float": "an integer",
             "float_parsing": "a number", "float_type": "a number", "finite_number": "a finite number",
             "bool_parsing": "true or false", "bool_type": "true or false", "string_type": "a string",
             "model_type": "a table", "model_attributes_type": "a table", "dict_type": "a table"}
_TOML_AT = re.compile(r"^(?P<msg>.*?)\s*\(at (?:line (?P<line>\d+), column (?P<col>\d+)|end of document)\)$")


def format_errors(exc: BaseException, source: str = "spec", assignments: Iterable[str] = (),
                  root: type[BaseModel] = ExperimentSpec) -> list[str]:
    """One line per problem of ``exc`` (raised by :func:`protocol.spec.load_spec` or ``parse_spec``), each
    starting with ``source:`` (the file name, say). A problem in a field set by one of ``assignments``
    (``KEY=VALUE`` texts, as ``--set``) says so. ``root`` is the model that was validated."""
    if isinstance(exc, ValidationError):
        assigned = [(a, a.partition("=")[0].strip()) for a in assignments]
        errors = exc.errors(include_url=False)
        lines = [f"{source}: {_problem(e, root, assigned)}" for e in errors[:MAX_PROBLEMS]]
        if len(errors) > MAX_PROBLEMS:
            lines.append(f"{source}: ... and {len(errors) - MAX_PROBLEMS} more problems")
        return lines
    if isinstance(exc, tomllib.TOMLDecodeError):
        m = _TOML_AT.match(str(exc))
        if m and m["line"]:
            return [f"{source}: line {m['line']}, column {m['col']}: invalid TOML: {m['msg']}"]
        return [f"{source}: invalid TOML: {m['msg'] + ' at the end of the file' if m else exc}"]
    if isinstance(exc, UnicodeDecodeError):
        return [f"{source}: not a text file (invalid UTF-8 at byte {exc.start})"]
    if isinstance(exc, IsADirectoryError):
        return [f"{source}: is a directory, not a spec file"]
    if isinstance(exc, FileNotFoundError):
        return [f"{source}: no such file"]
    if isinstance(exc, OSError):
        return [f"{source}: cannot read: {exc.strerror or exc}"]
    return [f"{source}: {exc}"]


def field_path(loc: Sequence[str | int], root: type[BaseModel] = ExperimentSpec) -> str:
    """A pydantic error location as the dotted path a spec file uses (``("model", "imro", "x")`` is
    ``model.x``: the middle part is the union's tag, not a field)."""
    return ".".join(_walk(loc, root)[0]) or "<spec>"


def _walk(loc: Sequence[str | int], root: type[BaseModel]):
    """(path parts, the model the last part belongs to, the tags of the last part if a tagged union, the model
    of the last part's value)."""
    parts: list[str] = []
    owner: type[BaseModel] | None = None
    cls: type[BaseModel] | None = root
    tags: dict[str, type[BaseModel]] = {}
    i = 0
    while i < len(loc):
        part = loc[i]
        parts.append(str(part))
        owner, field = cls, (cls.model_fields.get(part) if cls is not None and isinstance(part, str) else None)
        cls, tags = None, {}
        if field is not None:
            tags = _variants(field.annotation) if field.discriminator else {}
            if tags:
                if i + 1 < len(loc) and loc[i + 1] in tags:
                    cls = tags[loc[i + 1]]
                    i += 1
            elif _is_model(field.annotation):
                cls = field.annotation   # type: ignore[assignment]  # a BaseModel subclass (_is_model)
        i += 1
    return parts, owner, tags, cls


def _variants(annotation) -> dict[str, type[BaseModel]]:
    """``name`` tag -> model of a discriminated union of models."""
    out: dict[str, type[BaseModel]] = {}
    for arm in typing.get_args(annotation):
        if _is_model(arm) and "name" in arm.model_fields:
            out.update({tag: arm for tag in typing.get_args(arm.model_fields["name"].annotation)})
    return out


def _is_model(t) -> bool:
    return inspect.isclass(t) and issubclass(t, BaseModel)


def _problem(error: dict, root: type[BaseModel], assigned: list[tuple[str, str]]) -> str:
    parts, owner, tags, cls = _walk(error["loc"], root)
    path = ".".join(parts) or "<spec>"
    kind, value, ctx = error["type"], error.get("input"), error.get("ctx") or {}
    if kind == "extra_forbidden":
        known = sorted(owner.model_fields) if owner is not None else []
        match = difflib.get_close_matches(parts[-1], known, n=1)
        hint = f"did you mean {match[0]}?" if match else f"known fields: {', '.join(known)}"
        text = f"{path}: unknown field ({hint})"
    elif kind == "union_tag_invalid":
        names = list(tags) or re.findall(r"'([^']*)'", ctx.get("expected_tags", ""))
        tag = value.get("name") if isinstance(value, dict) else ctx.get("tag")
        match = difflib.get_close_matches(str(tag), names, n=1)
        text = (f"{path}.name: unknown {parts[-1]} {_show(tag)}"
                + (f" (did you mean {match[0]}?)" if match else "") + f"; expected one of: {', '.join(names)}")
    elif kind == "union_tag_not_found":
        text = f"{path}.name: missing; expected one of: {', '.join(tags)}"
    elif kind == "missing":
        text = f"{path}: required" + (f" (a [{path}] table with name = one of: {', '.join(tags)})" if tags else "")
    elif kind in _BOUNDS:
        op, key = _BOUNDS[kind]
        text = f"{path}: must be {op} {ctx.get(key)}, got {_show(value)}"
    elif kind == "literal_error":
        choices = re.findall(r"'([^']*)'", ctx.get("expected", ""))
        match = difflib.get_close_matches(str(value), choices, n=1) if isinstance(value, str) else []
        expected = re.sub(r"'([^']*)'", r'"\1"', str(ctx.get("expected")))
        text = (f"{path}: expected {expected}, got {_show(value)}"
                + (f" (did you mean {match[0]}?)" if match else ""))
    elif kind in _EXPECTED:
        text = f"{path}: expected {_EXPECTED[kind]}, got {_show(value)}"
    elif kind == "value_error":
        text = f"{path}: {error['msg'].removeprefix('Value error, ')}"
    else:
        msg = error["msg"]
        text = f"{path}: {msg[:1].lower() + msg[1:]}, got {_show(value)}"
    origin = [a for a, key in assigned if key == path or key.startswith(path + ".") or path.startswith(key + ".")]
    return text + (f" (set by {origin[-1]})" if origin else "")


def _show(value) -> str:
    """A value as it would be written in TOML (shortened)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, dict):
        return "a table"
    try:
        text = json.dumps(value)
    except (TypeError, ValueError):
        text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."
