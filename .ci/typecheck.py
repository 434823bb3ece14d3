"""The type check of CI: mypy on the packages ([tool.mypy] in pyproject.toml) against a baseline that only shrinks.

The baseline (.ci/mypy-baseline.json) counts mypy's errors per file and error code: the check fails when any file
has more errors of a code than the baseline allows (a change added one), and says where the baseline can be
lowered. ``--update`` rewrites the baseline to the current counts; only run it when the counts went down.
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
    worse = {k: (n, allowed[k]) for k, n in now.items() if n > allowed[k]}
    better = {k: (n, allowed[k]) for k, n in allowed.items() if now[k] < n}
    for k, (n, a) in sorted(worse.items()):
        print(f"typecheck: {k}: {n} errors, the baseline allows {a} (run mypy to see them)")
    if better:
        print(f"typecheck: {len(better)} entries are below the baseline: `python .ci/typecheck.py --update` "
              "lowers it")
    print(f"typecheck: {sum(now.values())} mypy errors, baseline {sum(allowed.values())}")
    return 1 if worse else 0


if __name__ == "__main__":
    sys.exit(main())
