"""The journal of a sweep: each finished run's result, one JSON line, written and flushed to disk at once.

``DIR/journal.jsonl`` is what makes a sweep resumable: a sweep started again
on the same folder reads it and skips every run whose id is there.  A line
cut short by a kill (the only line that can be: each is written whole, then
flushed and synced) is dropped when the journal is opened again.  JSON's
floats are written by ``repr``, so a row reads back to the same values.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from biped_slide.errors import OutputError

JOURNAL = "journal.jsonl"


class Journal:
    """Append-only results of one output folder.

    Parameters
    ----------
    folder : Path
        The sweep's output folder.
    """

    def __init__(self, folder: Path) -> None:
        self.path = Path(folder) / JOURNAL
        self._fh = None

    def read(self) -> dict[str, dict[str, Any]]:
        """run id -> result, for every whole line (a later line for the same id wins)."""
        out: dict[str, dict[str, Any]] = {}
        if not self.path.exists():
            return out
        with open(self.path, encoding="utf-8") as fh:
            for line in fh:
                if not line.endswith("\n"):
                    break  # a line cut short by a kill
                try:
                    result = json.loads(line)
                except json.JSONDecodeError:
                    continue
                if isinstance(result, dict) and isinstance(result.get("run_id"), str) and "row" in result:
                    out[result["run_id"]] = result
        return out

    def open(self) -> None:
        """Open for appending, first cutting a line left half-written by a kill."""
        try:
            if self.path.exists():
                data = self.path.read_bytes()
                if data and not data.endswith(b"\n"):
                    with open(self.path, "r+b") as fh:
                        fh.truncate(data.rfind(b"\n") + 1)
            self._fh = open(self.path, "a", encoding="utf-8")  # held open for the sweep, closed by close()
        except OSError as exc:
            raise OutputError(f"cannot write {self.path}: {exc.strerror or exc}") from None

    def append(self, result: dict[str, Any]) -> None:
        """Write one result as a line, flushed and synced before returning."""
        if self._fh is None:
            self.open()
        assert self._fh is not None
        self._fh.write(json.dumps(result, sort_keys=True, allow_nan=True) + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None
