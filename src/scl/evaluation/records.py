"""The folder of a resumable evaluation (``scl evaluate --out DIR``, CONTRACT.md §6).

``DIR/settings.json`` holds what the episodes depend on (planner, scene ranges, seed stream,
sensors, execution); ``DIR/episodes.jsonl`` one JSON record per finished episode, appended as
each one ends; ``DIR/summary.json`` the metrics over the requested episodes, written at the end.
A rerun of the same command skips the episodes already recorded, so an interrupted evaluation
loses at most the episode that was running. A rerun with other settings is refused (its
episodes would not be comparable); ``--num-scenes`` may grow, as a dataset's may.

The object keeps only the recorded indices, not the rows: an evaluation of thousands of
episodes in parallel streams each row to the file and reads them back once, for the summary.
An index is recorded once: a second row for it (a retried shard's) is not appended.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from scl.core.errors import SclError
from scl.core.outputs import write_text_atomic

SETTINGS_FILE = "settings.json"
EPISODES_FILE = "episodes.jsonl"
SUMMARY_FILE = "summary.json"
#: settings a rerun may change without making the recorded episodes incomparable
_MAY_CHANGE = ("num_scenes",)


class EvaluationFolderError(SclError):
    """An evaluation folder that holds other settings or cannot be read (one line)."""


class EpisodeRecords:
    """The episodes recorded in an evaluation folder, and appending new ones."""

    def __init__(self, folder: str | Path, settings: Mapping[str, Any]) -> None:
        self.folder = Path(folder)
        self.settings = dict(settings)
        self._indices: set[int] = set()
        self.folder.mkdir(parents=True, exist_ok=True)
        self._check_settings()
        self._load()

    @property
    def episodes_path(self) -> Path:
        return self.folder / EPISODES_FILE

    def _check_settings(self) -> None:
        path = self.folder / SETTINGS_FILE
        if path.exists():
            try:
                stored = json.loads(path.read_text(encoding="utf-8"))
            except (OSError, ValueError):
                raise EvaluationFolderError(f"{path}: unreadable; use another --out") from None
            keys = (set(stored) | set(self.settings)) - set(_MAY_CHANGE)
            differ = sorted(k for k in keys if stored.get(k) != self.settings.get(k))
            if differ:
                raise EvaluationFolderError(
                    f"{self.folder}: holds an evaluation with other settings "
                    f"({', '.join(differ)}); use another --out or the same settings"
                )
        write_text_atomic(path, json.dumps(self.settings, indent=1, sort_keys=True) + "\n")

    def _load(self) -> None:
        """Read the recorded episodes; a line cut short by a kill is dropped (and the file
        rewritten without it), so that the episode runs again."""
        if not self.episodes_path.exists():
            return
        lines = self.episodes_path.read_text(encoding="utf-8").splitlines()
        kept = []
        for line in lines:
            try:
                row = json.loads(line)
                index = int(row["index"])
            except (ValueError, KeyError, TypeError):
                continue
            if index in self._indices:
                continue  # a duplicate, from before duplicates were refused
            self._indices.add(index)
            kept.append(line)
        if len(kept) != len(lines):
            write_text_atomic(self.episodes_path, "".join(k + "\n" for k in kept))

    def indices(self) -> set[int]:
        """The recorded episode indices."""
        return set(self._indices)

    def done(self) -> dict[int, dict]:
        """Recorded rows by episode index (read from the file)."""
        if not self.episodes_path.exists():
            return {}
        rows = {}
        for line in self.episodes_path.read_text(encoding="utf-8").splitlines():
            row = json.loads(line)
            rows.setdefault(int(row["index"]), row)
        return rows

    def rows(self, count: int) -> list[dict]:
        """The rows of episodes ``0 .. count-1``, in index order (all must be recorded)."""
        done = self.done()
        missing = [i for i in range(count) if i not in done]
        if missing:
            raise EvaluationFolderError(
                f"{self.folder}: {len(missing)} episode(s) not recorded (first: {missing[0]})"
            )
        return [done[i] for i in range(count)]

    def append(self, row: dict) -> bool:
        """Record one finished episode (one line, flushed before returning); ``False`` (and
        nothing written) when its index is recorded already."""
        index = int(row["index"])
        if index in self._indices:
            return False
        with self.episodes_path.open("a", encoding="utf-8") as f:
            f.write(json.dumps(row, allow_nan=False) + "\n")
        self._indices.add(index)
        return True

    def write_summary(self, summary: Mapping[str, Any]) -> Path:
        return write_text_atomic(
            self.folder / SUMMARY_FILE, json.dumps(summary, indent=1, allow_nan=False) + "\n"
        )
