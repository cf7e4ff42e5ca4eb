"""The accepted goals that have not finished, on disk, so a reasoner restart does not lose them.

A goal's progress (which action it waits for, which candidate it tries) belongs to the process
that died with it; replaying that would act on replies that will never come. So the journal
keeps only the goals themselves and a restarted reasoner runs each again from its first phase
(look, then solve from what it sees now), which is what a person re-issuing it would get.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

from hanging.files import write_json_atomic
from hanging.schema import Goal

log = logging.getLogger(__name__)


class GoalJournal:
    def __init__(self, path: str | Path | None):
        self.path = Path(path) if path else None
        self._saved: list[dict] | None = None

    def load(self) -> list[Goal]:
        """Goals saved by an earlier run; an unreadable journal is logged and ignored."""
        if self.path is None or not self.path.exists():
            return []
        try:
            items = json.loads(self.path.read_text())
            return [Goal(str(g["goal_id"]), str(g["kind"]), tuple(str(a) for a in g["args"]))
                    for g in items]
        except (OSError, ValueError, KeyError, TypeError) as exc:
            log.warning("goal journal %s unreadable (%s); starting without its goals", self.path, exc)
            return []

    def save(self, active: list[Goal]) -> None:
        """Write the active goals if they changed (atomically: a crash leaves old or new)."""
        if self.path is None:
            return
        items = [{"goal_id": g.goal_id, "kind": g.kind, "args": list(g.args)} for g in active]
        if items == self._saved:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        write_json_atomic(self.path, items)
        self._saved = items
