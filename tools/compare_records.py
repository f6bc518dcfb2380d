"""Compare two batches' records, key by key (method, index), ignoring timings.

Used to check that a refactor keeps behaviour: ``python tools/compare_records.py A B`` prints
each (method, index) whose record differs in anything but wall-clock times, and a count.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

_TIMINGS = ("wall_s", "wall_seconds", "cpu_s", "cpu_seconds")


def _strip(value: Any) -> Any:
    """``value`` without timing fields (``*wall_s``, ``*wall_seconds``, ``stages``)."""
    if isinstance(value, dict):
        return {k: _strip(v) for k, v in value.items()
                if not (k.endswith(_TIMINGS) or k == "stages")}
    if isinstance(value, list):
        return [_strip(v) for v in value]
    return value


def load(folder: Path) -> dict[tuple[str, int], dict]:
    """A batch's records by (method, index), timings stripped."""
    records = {}
    for line in (folder / "episodes.jsonl").read_text().splitlines():
        if line.strip():
            r = json.loads(line)
            records[(r["method"], r["index"])] = _strip(r)
    return records


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a", type=Path)
    ap.add_argument("b", type=Path)
    args = ap.parse_args()
    a, b = load(args.a), load(args.b)
    differ = 0
    for key in sorted(set(a) | set(b)):
        ra, rb = a.get(key, {}), b.get(key, {})
        fields = sorted(k for k in set(ra) | set(rb) if ra.get(k) != rb.get(k))
        if fields:
            differ += 1
            print(key, {k: (ra.get(k), rb.get(k)) for k in fields})
    print(f"{args.a} vs {args.b}: {len(a)} / {len(b)} records, {differ} differ")
    return 1 if differ else 0


if __name__ == "__main__":
    raise SystemExit(main())
