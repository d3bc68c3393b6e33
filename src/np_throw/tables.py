"""Reading a named-column CSV that a person may have written: errors that name the file, the
missing columns and the line of a cell that is not a finite number."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd


def read_table(path: str | Path, columns: list[str], what: str, optional: list[str] | tuple[str, ...] = ()
               ) -> pd.DataFrame:
    """The CSV at ``path`` with at least ``columns`` (``what`` names its kind in errors); those and
    the ``optional`` columns it has converted to float64, each cell finite."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what} file not found: {path}")
    try:
        df = pd.read_csv(path)
    except (pd.errors.EmptyDataError, pd.errors.ParserError, UnicodeDecodeError) as err:
        raise ValueError(f"{path}: not a {what} CSV ({str(err).splitlines()[0]})") from None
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
