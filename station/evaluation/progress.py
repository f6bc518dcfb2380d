"""The batch evaluation's progress bar (shared by every backend)."""

from __future__ import annotations

import sys
from typing import Any


class Progress:
    """tqdm bar: episodes done, pick success so far, failures, ETA."""

    def __init__(self, total: int, records: list[dict[str, Any]], enabled: bool) -> None:
        from tqdm import tqdm

        self.done = len(records)
        self.picked = sum(bool(r.get("pick_success")) for r in records)
        self.failed = sum(r.get("status") != "ok" for r in records)
        self.bar = tqdm(total=total, initial=self.done, desc="evaluate", unit="ep",
                        file=sys.stderr, disable=not enabled, dynamic_ncols=True)
        self._postfix()

    def add(self, record: dict[str, Any]) -> None:
        self.done += 1
        self.picked += bool(record.get("pick_success"))
        self.failed += record.get("status") != "ok"
        self._postfix()
        self.bar.update(1)

    def _postfix(self) -> None:
        rate = f"{100.0 * self.picked / self.done:.0f}%" if self.done else "-"
        self.bar.set_postfix_str(f"pick {self.picked}/{self.done} ({rate}), failed {self.failed}",
                                 refresh=False)

    def close(self) -> None:
        self.bar.close()
