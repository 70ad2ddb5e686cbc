"""The report's tables as data and as CSV files: every table a report shows (Table 3, Table 5/7,
Table 6, the verdict, the provenance) kept with its numbers unformatted, and written as one CSV
per table.

CSV: UTF-8, comma-separated, one header row (the table's column names, units in them as in the
report), one row per table row; numbers in full precision (``repr`` of the float, so they parse
back to the same value), an empty field for a missing value, ``true``/``false`` for booleans.
"""

from __future__ import annotations

import csv
import io
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from ..errors import InputError

__all__ = ["Table", "csv_text", "write_tables_csv"]


@dataclass
class Table:
    """One table of a report: its HTML ``id`` (also its CSV file name), caption, column names and
    rows of values (numbers, strings, booleans or None)."""

    id: str
    caption: str
    columns: list
    rows: list

    @property
    def file_name(self) -> str:
        """``<id>.csv`` with any character outside ``[A-Za-z0-9._-]`` replaced by ``_``."""
        return re.sub(r"[^A-Za-z0-9._-]", "_", self.id) + ".csv"


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "" if math.isnan(v) else repr(v)
    return str(v)


def csv_text(table: Table) -> str:
    """The CSV text of ``table`` (header row, then its rows; see the module docstring)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([str(c) for c in table.columns])
    for r in table.rows:
        w.writerow([_cell(v) for v in r])
    return buf.getvalue()


def write_tables_csv(tables: Sequence[Table], folder) -> dict[str, Path]:
    """Write one CSV per table into the existing ``folder`` (``<id>.csv``, :attr:`Table.file_name`);
    returns ``{table id: path}``. Atomicity is the caller's: the user's report writes into a
    :class:`~troughscan.io.run_folder.RunFolder`, which appears complete or not at all.

    Raises :class:`~troughscan.errors.InputError` when two tables share a file name.
    """
    folder = Path(folder)
    names: dict[str, str] = {}
    for t in tables:
        if t.file_name in names:
            raise InputError("tables", f"tables {names[t.file_name]!r} and {t.id!r} share the file {t.file_name}")
        names[t.file_name] = t.id
    for t in tables:
        (folder / t.file_name).write_text(csv_text(t), encoding="utf-8")
    return {t.id: folder / t.file_name for t in tables}
