"""A sweep's results: its table (:class:`SweepResult`, printed and written as Parquet) and the progress line drawn
while its runs go on (:class:`Progress`), apart from how the runs are made (:mod:`flowcore.sweeps`)."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from flowcore import files
from flowcore.runtime.stats import table

MARK = (b"flowcore", b"sweep table")  # the key and value in the metadata of every table a sweep writes


def _not_a_sweeps(path: Path) -> str | None:
    """Why the Parquet file at ``path`` is not a table a sweep wrote (no :data:`MARK` in its metadata); None where
    it is one."""
    try:
        import pyarrow.parquet as parquet
    except ImportError:
        return f"without pyarrow its metadata cannot be read to tell; {TABLE_NEEDS}"
    try:
        metadata = parquet.read_schema(path).metadata or {}
    except Exception as error:  # pyarrow's ArrowInvalid and OSError: a damaged file
        return f"pyarrow cannot read it ({error})"
    if metadata.get(MARK[0]) == MARK[1]:
        return None
    return f"its metadata has no mark of a flowcore sweep; {files.BEFORE_MARKS}: give the sweep another output"


PARQUET = files.Kind("Parquet table", b"PAR1", False, ".parquet", not_ours=_not_a_sweeps)


@dataclass
class SweepResult:
    """A sweep's rows (one per run: ``run``, its overrides, ``status``, ``error``, its metrics, ``wall_s``,
    ``recording``, ``log``), and the Parquet table written (None when pandas or pyarrow is missing)."""

    rows: list[dict[str, Any]]
    table_path: Path | None
    interrupted: bool = False

    @property
    def failed(self) -> list[dict[str, Any]]:
        return [row for row in self.rows if row["status"] != "ok"]

    def to_pandas(self):
        import pandas as pd

        return pd.DataFrame(self.rows)

    def __str__(self) -> str:
        """The table: a row per run, its overrides, status and metrics (a failed run's error is its last cell)."""
        hidden = {"recording", "started", "exit_code", "log"} | ({"error"} if not self.failed else set())
        shown = [column for column in _columns(self.rows) if column not in hidden]
        if "error" in shown:
            shown.append(shown.pop(shown.index("error")))
        cells = [tuple(shown)] + [tuple(_cell(row.get(column, "")) for column in shown) for row in self.rows]
        return table(cells)


def _columns(rows: list[dict]) -> list[str]:
    return list(dict.fromkeys(column for row in rows for column in row))


def _cell(value: Any) -> str:
    text = str(value)
    if isinstance(value, float) and len(text) > 8:
        text = f"{value:.4g}"
    return text if len(text) <= 60 else text[:57] + "..."


TABLE_NEEDS = "pandas and pyarrow (pip install 'flowcore[cluster]')"  # what writing the table takes


def table_writer():
    """pandas where it and pyarrow (its Parquet engine) are installed, so that a table can be written; else None."""
    try:
        import pandas as pd
        import pyarrow  # noqa: F401  (pandas' Parquet engine)
    except ImportError:
        return None
    return pd


def write_table(rows: list[dict[str, Any]], target: Path) -> Path | None:
    """The rows as Parquet at ``target`` (written beside it, renamed at the end), or None without
    :data:`TABLE_NEEDS`."""
    pd = table_writer()
    if pd is None:
        return None
    frame = pd.DataFrame(rows)
    for column in frame.columns:  # a column of mixed kinds (a list beside a number) as text, which Parquet holds
        kinds = {
            float if isinstance(value, (int, float)) and not isinstance(value, bool) else type(value)
            for value in frame[column]
            if value is not None
        }
        if frame[column].dtype == object and len(kinds) > 1:
            frame[column] = frame[column].map(repr)
    import pyarrow as pa
    import pyarrow.parquet as parquet

    table = pa.Table.from_pandas(frame, preserve_index=False)
    table = table.replace_schema_metadata({**(table.schema.metadata or {}), MARK[0]: MARK[1]})
    with files.Output(target, PARQUET) as out:
        parquet.write_table(table, out.file)
    return target


class Progress:
    """The sweep's progress line on a terminal: runs done (failed among them), running, waiting."""

    def __init__(self, stream, total: int, ray, wanted: bool | None):
        from flowcore.progress import ProgressBar

        self.stream, self.total, self.ray = stream, total, ray
        self.wanted = ProgressBar.wanted(stream) if wanted is None else wanted
        self.started = time.monotonic()

    def line(self, rows: list[dict]) -> str:
        done = sum("status" in row for row in rows)
        failed = sum(row.get("status") == "failed" for row in rows)
        slots = int(self.ray.available_resources().get("CPU", 0)) if self.ray.is_initialized() else 0
        running = min(self.total - done, max(int(self.ray.cluster_resources().get("CPU", 1)) - slots, 0))
        filled = round(22 * done / max(self.total, 1))
        return (
            f"sweep |{'#' * filled}{' ' * (22 - filled)}| {done}/{self.total} done ({failed} failed), "
            f"{running} running, {time.monotonic() - self.started:.0f} s"
        )

    def draw(self, rows: list[dict]) -> None:
        if self.wanted:
            self.stream.write("\r" + self.line(rows))
            self.stream.flush()

    def close(self, rows: list[dict]) -> None:
        if self.wanted:
            self.stream.write("\r" + self.line(rows) + "\n")
            self.stream.flush()
