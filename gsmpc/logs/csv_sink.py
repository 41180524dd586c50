"""The CSV of a case, ``<out_dir>/<case>.csv``: the contract columns, then the controller's
diagnostics (wall-clock ones only with --timings), one row per control step."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .files import write_csv
from .records import CaseInfo, csv_columns

__all__ = ["CsvSink"]


class CsvSink:
    """Written from the finished trace in one go (atomically, row count verified)."""

    @classmethod
    def for_run(cls, ctx) -> "CsvSink":
        return cls(ctx.out_dir)

    def __init__(self, out_dir: Path) -> None:
        self.out_dir = Path(out_dir)
        self._info: CaseInfo | None = None

    def begin(self, info: CaseInfo) -> None:
        self._info = info

    def record(self, row: dict[str, Any]) -> None:
        pass

    def event(self, t: float, text: str, level: str = "info") -> None:
        pass

    def finish(self, result: Any) -> list[Path]:
        info = self._info
        self.out_dir.mkdir(parents=True, exist_ok=True)
        cols = csv_columns(info.fields, info.timings)
        return [write_csv(self.out_dir / f"{info.case}.csv", result.trace, cols)]

    def abort(self) -> None:
        pass
