"""Reading a spec file for a command: ``--set`` assignments, ``--runs`` / ``--seed``, one-line errors."""
from __future__ import annotations

import sys

from protocol.spec import ExperimentSpec, load_spec, with_environment
from protocol.spec_errors import format_errors


def fail(msg: str) -> int:
    """Print ``msg`` on stderr; returns the exit code of a refused invocation (2)."""
    print(msg, file=sys.stderr)
    return 2


def spec_from_file(path: str, runs: int | None = None, seed: int | None = None,
                   assignments: list[str] | None = None) -> ExperimentSpec:
    """The spec file with ``--set KEY=VALUE`` assignments, then ``--runs`` / ``--seed``, its environment made
    and described (:func:`protocol.spec.with_environment`); exits (code 2) with one line per problem, each naming
    the file and the field."""
    sets = list(assignments or [])
    sets += [f"runs={runs}"] if runs is not None else []
    sets += [f"seed={seed}"] if seed is not None else []
    try:
        return with_environment(load_spec(path, sets))
    except (OSError, ValueError) as exc:   # pydantic's ValidationError and TOMLDecodeError are ValueErrors
        raise SystemExit(fail("\n".join(format_errors(exc, path, sets)))) from None
