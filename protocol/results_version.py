"""The results version: which code produced a stored run.

A run is a pure function of (spec, run index) for one version of the code, and an experiment id hashes the
spec, not the code. So a change that alters any result (a start state, an evaluation seed, a fitness, a step
of the search) must bump :data:`RESULTS_VERSION`; tests/test_golden.py pins such values and fails until the
version is bumped with them. Every stored run and checkpoint records the version of the code that wrote it:
``--resume``, ``grn reproduce --stored`` and a coordinator's resume refuse to mix versions, ``grn compare``
warns. A run stored without a version (by code that predates it) is version 0, "unrecorded". A worker's pulls
and results carry its code's version too: a coordinator gives no work to, and takes no results from, a worker of
another version.
"""
from __future__ import annotations

from collections import Counter

RESULTS_VERSION = 1
UNRECORDED = 0


def label(version: int) -> str:
    """``results version 3``; version 0 says that it is unknown."""
    return f"results version {version}" + (" (unrecorded)" if version == UNRECORDED else "")


def foreign(counts: Counter[int] | dict[int, int], what: str) -> str | None:
    """``12 runs stored by results version 1`` for the counts (version -> how many ``what``) of versions other
    than this code's, or None when there are none."""
    other = sorted((v, n) for v, n in counts.items() if v != RESULTS_VERSION and n)
    if not other:
        return None
    parts = [f"{n} {what if n != 1 else what.rstrip('s')} stored by {label(v)}" for v, n in other]
    return ", ".join(parts)


def mix_message(eid: str, runs: Counter[int] | dict[int, int], checkpoints: Counter[int] | dict[int, int],
                hint: str) -> str | None:
    """One line naming what ``eid`` holds from other code, this code's version and ``hint`` (what to do), or
    None when everything stored for it is this code's."""
    parts = [p for p in (foreign(runs, "runs"), foreign(checkpoints, "run checkpoints")) if p]
    if not parts:
        return None
    return f"{eid}: {', '.join(parts)}, this code is version {RESULTS_VERSION}; {hint}"


def other_code(who: str, version: int) -> str:
    """Why a coordinator and a worker of different results versions do not work together."""
    return (f"{who} runs code of {label(version)} and this coordinator code of {label(RESULTS_VERSION)}: an "
            "experiment must not mix their results; install the same grn-control release on every host")


RESUME_HINT = "re-run without --resume (or with another --db)"


def versions_cell(versions: list[int]) -> str:
    """``grn list``'s column for an experiment's run versions: ``v1``, ``v0 (unrecorded)``, ``v1 (other code:
    this is v2)``, or ``-`` without stored runs."""
    cell = ",".join(f"v{v}" for v in versions) or "-"
    if UNRECORDED in versions:
        return f"{cell} (unrecorded)"
    if any(v != RESULTS_VERSION for v in versions):
        return f"{cell} (other code: this is v{RESULTS_VERSION})"
    return cell


def versions_warning(baseline: str, baseline_versions: list[int], variant: str,
                     variant_versions: list[int]) -> str | None:
    """``grn compare``'s one warning line when the two experiments' runs are not all of one results version
    (they came from different code), else None."""
    if len(set(baseline_versions) | set(variant_versions)) <= 1:
        return None

    def side(eid: str, versions: list[int]) -> str:
        return f"{eid} is " + (" and ".join(label(v) for v in versions) or "no stored runs")
    return (f"warning: {side(baseline, baseline_versions)}, {side(variant, variant_versions)}: "
            f"the two came from different code")
