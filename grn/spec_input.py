"""Any way of giving a spec (a TOML file, a TOML string, a dict, an ExperimentSpec) made an ExperimentSpec."""
from __future__ import annotations

import os
import tomllib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, Union

from pydantic import ValidationError

from grn.errors import SpecError
from protocol.spec import ExperimentSpec, parse_spec, with_assignments, with_environment
from protocol.spec_errors import field_path, format_errors

__all__ = ["SpecSource", "as_spec"]

SpecSource = Union[ExperimentSpec, Mapping[str, Any], str, Path]
"""An ExperimentSpec; a mapping of its fields; a path (str or Path) to a .toml file; or TOML text."""


def as_spec(source: SpecSource, assignments: Iterable[str] = ()) -> ExperimentSpec:
    """``source`` validated, with each ``dotted.key=VALUE`` of ``assignments`` applied first (as ``--set``).

    A str is a file path when it is one line ending in ``.toml`` or naming an existing file, else TOML text.

    Raises:
        SpecError: (a ValueError) one line naming the file and the first offending field.
    """
    assignments = list(assignments)
    if isinstance(source, ExperimentSpec) and not assignments:
        return _described(source, origin="spec")
    origin = "spec"
    if isinstance(source, ExperimentSpec):
        data = source.model_dump(mode="json")
    elif isinstance(source, Mapping):
        data = dict(source)
    elif isinstance(source, Path) or (isinstance(source, str) and _is_path(source)):
        origin = f"spec {source}"
        data = _read_toml_file(Path(source))
    elif isinstance(source, str):
        data = _parse_toml(source, origin)
    else:
        raise SpecError(f"a spec is an ExperimentSpec, a dict, TOML text or a .toml path, not {type(source).__name__}")
    try:
        spec = parse_spec(with_assignments(data, assignments))
    except ValidationError as exc:
        first, error = format_errors(exc, f"invalid {origin}", assignments)[0], exc.errors()[0]
        field = field_path(error["loc"]) + (".name" if error["type"] == "union_tag_invalid" else "")
        more = len(exc.errors()) - 1
        raise SpecError(first + (f" (and {more} more)" if more else ""), field) from None
    except ValueError as exc:  # a malformed assignment
        raise SpecError(f"invalid {origin}: {exc}") from None
    return _described(spec, origin)


def _described(spec: ExperimentSpec, origin: str) -> ExperimentSpec:
    """The spec with its environment made and described here, the client side (:func:`with_environment`)."""
    try:
        return with_environment(spec)
    except ValueError as exc:
        text = str(exc)
        field = text.split(":", 1)[0] if text.startswith("plant") else "plant"
        raise SpecError(f"invalid {origin}: {text}", field) from None


def _is_path(text: str) -> bool:
    return "\n" not in text and (text.rstrip().endswith(".toml") or os.path.isfile(text))


def _read_toml_file(path: Path) -> dict:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise SpecError(f"cannot read spec {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise SpecError(f"cannot read spec {path}: not UTF-8 text") from None
    return _parse_toml(text, f"spec {path}")


def _parse_toml(text: str, origin: str) -> dict:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"invalid {origin}: not TOML: {exc}") from None
