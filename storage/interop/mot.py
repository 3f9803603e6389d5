"""A reader of OpenSim Storage text files (.mot, .sto).

The format: header lines up to a line `endheader` (the first line may be the table's name;
`key=value` lines such as `version=1`, `nRows=211`, `nColumns=24`, `inDegrees=yes`), then one
tab-separated line of column names, the first of them `time`, then one row of numbers per line
(tabs or spaces between them). Trailing tabs on any line are ignored (some tools pad every line
to the table's width). A file that does not fit is refused with one MusclegaitError line naming
the file (and the line) and the problem.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gaits.errors import FormatError, MusclegaitError


@dataclass(frozen=True, eq=False)
class Storage:
    """One table: `columns` (without time), `time` (T,), `data` (T, n); `in_degrees` from the
    header's inDegrees (rotations in degrees), `header` {key: value} as written."""
    name: str
    columns: tuple[str, ...]
    time: np.ndarray
    data: np.ndarray
    in_degrees: bool = False
    header: dict = field(default_factory=dict)

    def column(self, name: str) -> np.ndarray:
        """The (T,) values of one column; MusclegaitError naming the columns there are."""
        try:
            return self.data[:, self.columns.index(name)]
        except ValueError:
            raise MusclegaitError(f"{self.name}: no column {name!r} (columns: "
                                  f"{', '.join(self.columns)})") from None

    def has(self, name: str) -> bool:
        return name in self.columns


def read(path) -> Storage:
    """Parse an OpenSim .mot/.sto text file (see the module's docstring)."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise MusclegaitError(f"{path}: cannot read ({exc.strerror or exc})") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise FormatError(path, None, None, f"not a UTF-8 text file (byte {exc.start})") from None
    lines = [line.rstrip("\t\r ") for line in text.split("\n")]
    if not any(lines):
        raise FormatError(path, None, None, "empty file")
    try:
        end = next(i for i, line in enumerate(lines) if line.strip().lower() == "endheader")
    except StopIteration:
        raise FormatError(path, None, None, "no 'endheader' line: not an OpenSim storage file") from None
    header, name = {}, path.name
    for i, line in enumerate(lines[:end]):
        if "=" in line:
            key, value = line.split("=", 1)
            header[key.strip()] = value.strip()
        elif i == 0 and line.strip():
            name = line.strip()
    name = header.get("name", name)
    k = end + 1
    while k < len(lines) and not lines[k].strip():
        k += 1
    if k >= len(lines):
        raise FormatError(path, None, None, "no column names after 'endheader'")
    columns = [c.strip() for c in lines[k].split("\t")]
    if len(columns) == 1:                               # space-separated names
        columns = lines[k].split()
    if columns[0].lower() != "time":
        raise FormatError(path, k + 1, "columns", f"the first column is {columns[0]!r}, not "
                          "'time': no time column")
    if len(set(columns)) != len(columns):
        dup = next(c for c in columns if columns.count(c) > 1)
        raise FormatError(path, k + 1, "columns", f"column {dup!r} appears twice")
    rows = []
    for i in range(k + 1, len(lines)):
        line = lines[i]
        if not line.strip():
            continue
        items = line.split("\t") if "\t" in line else line.split()
        items = [x.strip() for x in items]
        if len(items) != len(columns):
            raise FormatError(path, i + 1, "row", f"{len(items)} values, the header names "
                              f"{len(columns)} columns")
        try:
            rows.append([float(x) for x in items])
        except ValueError:
            bad = next(x for x in items if not _is_float(x))
            raise FormatError(path, i + 1, "row", f"non-numeric value {bad!r}") from None
    if not rows:
        raise FormatError(path, None, None, "no rows of data")
    table = np.array(rows, float)
    for key, want in (("nRows", len(rows)), ("nColumns", len(columns))):
        if key in header and header[key].isdigit() and int(header[key]) != want:
            raise FormatError(path, None, key, f"the header says {header[key]}, the file has {want}")
    if not np.all(np.isfinite(table[:, 0])):
        raise FormatError(path, None, "time", "non-finite time")
    if np.any(np.diff(table[:, 0]) < 0):
        raise FormatError(path, None, "time", "times are not in increasing order")
    return Storage(name=name, columns=tuple(columns[1:]), time=table[:, 0].copy(),
                   data=table[:, 1:].copy(), in_degrees=header.get("inDegrees", "no").lower() == "yes",
                   header=header)


def _is_float(x: str) -> bool:
    try:
        float(x)
        return True
    except ValueError:
        return False
