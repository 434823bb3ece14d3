"""The type check of CI: mypy on the packages ([tool.mypy] in pyproject.toml) against a baseline that only shrinks.

The baseline (.ci/mypy-baseline.json) counts mypy's errors per file and error code. The check fails when a file
changed since the baseline was last written (git) has more errors of a code than the baseline allows: a change
added one. A file not changed since that has more errors only because a library's annotations changed (CI
installs the newest releases): that is said, not failed. It also says where the baseline can be lowered;
``--update`` rewrites it to the current counts (run it when they went down, or to accept a library's change).
"""
from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BASELINE = ROOT / ".ci" / "mypy-baseline.json"
ERROR = re.compile(r"^(?P<file>[^:]+):\d+: error: .*\[(?P<code>[a-z0-9-]+)\]$")


def current() -> Counter[str]:
    """``file [code]`` -> number of mypy errors now."""
    out = subprocess.run([sys.executable, "-m", "mypy"], cwd=ROOT, capture_output=True, text=True)
    if out.returncode not in (0, 1):
        raise SystemExit(f"mypy did not run (exit {out.returncode}):\n{out.stdout}{out.stderr}")
    found: Counter[str] = Counter()
    for line in out.stdout.splitlines():
        m = ERROR.match(line)
        if m:
            found[f"{m['file']} [{m['code']}]"] += 1
    return found


def changed_since_baseline() -> set[str] | None:
    """Files changed (committed or not) since the commit that last wrote the baseline; None without git."""
    def git(*args: str) -> str:
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    try:
        base = git("log", "-1", "--format=%H", "--", str(BASELINE.relative_to(ROOT))).strip()
        if not base:
            return None
        return set(git("diff", "--name-only", base).split()) | set(git("ls-files", "--others",
                                                                         "--exclude-standard").split())
    except (OSError, subprocess.CalledProcessError):
        return None


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--update", action="store_true", help="write the current counts as the new baseline")
    args = ap.parse_args()
    now = current()
    if args.update:
        BASELINE.write_text(json.dumps(dict(sorted(now.items())), indent=1) + "\n")
        print(f"typecheck: baseline written, {sum(now.values())} errors")
        return 0
    allowed = Counter(json.loads(BASELINE.read_text()))
    changed = changed_since_baseline()
    failed = False
    for key, n in sorted(now.items()):
        if n <= allowed[key]:
            continue
        file = key.rsplit(" [", 1)[0]
        ours = changed is None or file in changed
        failed |= ours
        print(f"typecheck: {key}: {n} errors, the baseline allows {allowed[key]}"
              + (" (run mypy to see them)" if ours else " in a file unchanged since the baseline: a library's "
                 "annotations changed; fix them or `python .ci/typecheck.py --update`"))
    lower = [k for k, n in allowed.items() if now[k] < n]
    if lower:
        print(f"typecheck: {len(lower)} entries are below the baseline: `python .ci/typecheck.py --update` lowers it")
    print(f"typecheck: {sum(now.values())} mypy errors, baseline {sum(allowed.values())}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
