"""Reading a named-column CSV that a person may have written: errors that name the file, a
repeated or missing column, and the line of a cell that is not a finite number.

Every table the package reads goes through :func:`read_csv`, which refuses what pandas would
mend silently: a file with no header, a header without rows (where rows are needed) and a
column name given twice (pandas renames the second ``qd_3`` to ``qd_3.1`` and the first is
the one used).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pandas as pd


def read_csv(path: str | Path, what: str, rows: bool = True) -> pd.DataFrame:
    """The CSV at ``path`` (``what`` names its kind in errors), its header checked: at least one
    column, no name given twice or blank; with ``rows``, at least one row."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what} file not found: {path}")
    try:
        with path.open(newline="") as fh:
            header = next(csv.reader(fh), None)
    except (OSError, UnicodeDecodeError, csv.Error) as err:
        raise ValueError(f"{path}: not a {what} CSV ({str(err).splitlines()[0]})") from None
    if not header or not any(c.strip() for c in header):
        raise ValueError(f"{path}: empty {what} file (no header line)")
    names = [c.strip() for c in header]
    if "" in names:
        raise ValueError(f"{path}:1: column {names.index('') + 1} of the header has no name")
    twice = sorted({c for c in names if names.count(c) > 1})
    if twice:
        raise ValueError(f"{path}:1: column {twice[0]!r} given twice{'' if len(twice) == 1 else f' (also {twice[1:]})'}"
                         ": a table names each column once")
    try:
        df = pd.read_csv(path)
    except (pd.errors.EmptyDataError, pd.errors.ParserError, UnicodeDecodeError) as err:
        raise ValueError(f"{path}: not a {what} CSV ({str(err).splitlines()[0]})") from None
    df.columns = names
    if rows and df.empty:
        raise ValueError(f"{path}: {what} file has a header but no rows")
    return df


def read_table(path: str | Path, columns: list[str], what: str, optional: list[str] | tuple[str, ...] = (),
               rows: bool = True) -> pd.DataFrame:
    """The CSV at ``path`` (see :func:`read_csv`) with at least ``columns``; those and the
    ``optional`` columns it has converted to float64, each cell finite."""
    path = Path(path)
    df = read_csv(path, what, rows=rows)
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise ValueError(f"{path}: missing columns {missing} (need {columns})")
    for col in [*columns, *(c for c in optional if c in df.columns)]:
        num = pd.to_numeric(df[col], errors="coerce")
        bad = ~np.isfinite(num.to_numpy(dtype=np.float64))
        if bad.any():
            k = int(np.argmax(bad))
            raise ValueError(f"{path}:{k + 2}: {col} = {df[col].iloc[k]!r} is not a finite number")
        df[col] = num.astype(np.float64)
    return df
