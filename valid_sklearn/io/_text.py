"""The text machinery of the KITTI-format readers: every frame's file joined into one
buffer with the source and line of every line, checked with numpy and parsed once by pandas;
frame ids and split files."""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from ..tables import (
    COLUMNS,
    NUMERIC_COLUMNS,
    KittiFormatError,
    check_rows,
    format_problem,
    is_frame_id,
)
from ._archive import decompress, read_members, read_regular

__all__ = ["PLACEHOLDERS", "read_frame_list"]

PathLike = str | os.PathLike

_LABEL_COLUMNS = COLUMNS[1:-1]
#: KITTI's "not given" values per column; the tables carry NaN instead.
PLACEHOLDERS: dict[str, float] = {
    "truncated": -1.0,
    "occluded": -1.0,
    "alpha": -10.0,
    "h": -1.0,
    "w": -1.0,
    "l": -1.0,
    "x": -1000.0,
    "y": -1000.0,
    "z": -1000.0,
    "ry": -10.0,
}


# --------------------------------------------------------------------------- sources
def _frame_set(frames: Iterable[str] | PathLike | None) -> list[str] | None:
    if frames is None:
        return None
    if isinstance(frames, (str, os.PathLike)):
        if Path(frames).is_file():
            return read_frame_list(frames)
        raise KittiFormatError(
            f"frames: got {str(frames)!r}, which is no file; expected a split file or a list "
            "of six-digit frame ids"
        )
    return _check_frame_ids(frames, "frames")


# --------------------------------------------------------------------------- parsing
class _Buffer:
    """Many text blobs joined into one, with the source and line number of every line."""

    def __init__(self, blobs: Sequence[bytes], sources: Sequence[str]):
        blobs = [b if b.endswith(b"\n") or not b else b + b"\n" for b in blobs]
        self.data = b"".join(blobs)
        self.sources = list(sources)
        lines_per_blob = np.array([b.count(b"\n") for b in blobs], dtype=np.int64)
        buf = np.frombuffer(self.data, dtype=np.uint8)
        self._check_bytes(buf, lines_per_blob)
        space = buf <= 32  # space, tab, CR, LF (and other control bytes)
        field_start = np.flatnonzero(~space[1:] & space[:-1]) + 1
        if buf.size and not space[0]:
            field_start = np.concatenate(([0], field_start))
        newlines = np.flatnonzero(buf == 10)
        n_lines = int(lines_per_blob.sum())
        self.fields = np.bincount(np.searchsorted(newlines, field_start), minlength=n_lines)
        self.blob_of_line = np.repeat(np.arange(len(blobs)), lines_per_blob)
        first_line = np.cumsum(lines_per_blob) - lines_per_blob
        self.line_no = np.arange(n_lines) - first_line[self.blob_of_line] + 1
        keep = self.fields > 0  # blank lines are fine, and are no rows
        self.row_blob = self.blob_of_line[keep]
        self.row_line = self.line_no[keep]

    def where(self, row: int) -> str:
        return f"{self.sources[self.row_blob[row]]} line {self.row_line[row]}"

    def _where_byte(self, pos: int, lines_per_blob: np.ndarray) -> str:
        line = int(np.count_nonzero(np.frombuffer(self.data[:pos], dtype=np.uint8) == 10))
        blob = int(np.searchsorted(np.cumsum(lines_per_blob), line, side="right"))
        first = int(lines_per_blob[:blob].sum())
        return f"{self.sources[min(blob, len(self.sources) - 1)]} line {line - first + 1}"

    def _check_bytes(self, buf: np.ndarray, lines_per_blob: np.ndarray) -> None:
        """Only text: control bytes other than tab, CR and LF, or bad UTF-8, name their line."""
        control = ((buf < 32) & (buf != 9) & (buf != 10) & (buf != 13)) | (buf == 127)
        if control.any():
            pos = int(np.flatnonzero(control)[0])
            raise KittiFormatError(
                f"{self._where_byte(pos, lines_per_blob)}: got control byte 0x{buf[pos]:02x}; "
                "expected text fields separated by spaces or tabs"
            )
        cr = np.flatnonzero(buf == 13)
        lone = cr[(cr + 1 >= buf.size) | (buf[np.minimum(cr + 1, buf.size - 1)] != 10)]
        if lone.size:  # pandas would end a line there, the line numbers would not
            raise KittiFormatError(
                f"{self._where_byte(int(lone[0]), lines_per_blob)}: got a carriage return "
                "inside the line; expected lines ending in LF or CRLF"
            )
        if (buf >= 128).any():
            try:
                self.data.decode("utf-8")
            except UnicodeDecodeError as exc:
                raise KittiFormatError(
                    f"{self._where_byte(exc.start, lines_per_blob)}: got byte "
                    f"0x{self.data[exc.start]:02x}, which is not UTF-8; expected UTF-8 text"
                ) from exc

    def check_fields(self, expected: Sequence[int], names: Sequence[str]) -> None:
        bad = (self.fields > 0) & ~np.isin(self.fields, expected)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            want = " or ".join(map(str, expected))
            raise KittiFormatError(
                f"{self.sources[self.blob_of_line[i]]} line {self.line_no[i]}: got "
                f"{self.fields[i]} fields; expected {want} ({' '.join(names)})"
            )

    def parse(self, names: Sequence[str], numeric: Sequence[str]) -> pd.DataFrame:
        n_rows = len(self.row_blob)
        if n_rows == 0:
            return pd.DataFrame(
                {c: np.empty(0, dtype=object if c not in numeric else float) for c in names}
            )
        data = self.data
        # fields split by single spaces (as KITTI writes them) parse twice as fast as any run
        # of whitespace
        single = not any(s in data for s in (b"\t", b"\r", b"  ", b" \n", b"\n ", b"\x0b"))
        single = single and not data.startswith(b" ")
        options = dict(
            sep=" " if single else r"\s+",
            header=None,
            names=list(names),
            keep_default_na=False,
            na_filter=False,
            quoting=csv.QUOTE_NONE,
            engine="c",
        )
        text = {c: str for c in names if c not in numeric}
        table = None
        lowered = data.lower()
        # numbers where numbers belong, without type inference; a float column would take
        # True and False as 1 and 0, so those go the checked way
        if b"true" not in lowered and b"false" not in lowered:
            try:
                table = pd.read_csv(
                    io.BytesIO(data), dtype={**text, **dict.fromkeys(numeric, float)}, **options
                )
            except ValueError:  # something else somewhere: read as text, found below
                pass
        if table is None:
            table = pd.read_csv(io.BytesIO(data), dtype=text, **options)
        if len(table) != n_rows:  # pragma: no cover - would be a parser bug
            raise RuntimeError(f"parsed {len(table)} rows, counted {n_rows} lines")
        if b'"' in data or b"'" in data:  # read literally (no quoting): a hand-edit, say so
            for col in text:
                quoted = table[col].str.contains("[\"']", regex=True).to_numpy()
                if quoted.any():
                    pos = int(np.flatnonzero(quoted)[0])
                    raise KittiFormatError(
                        format_problem(
                            self.where(pos), col, table[col].iloc[pos], "a name without quotes"
                        )
                    )
        for col in numeric:
            if table[col].dtype == np.float64:
                continue
            if table[col].dtype.kind in "fiu":
                table[col] = table[col].astype(np.float64)
                continue
            # text, or True/False that pandas read as booleans: neither is a number
            values = pd.to_numeric(table[col].astype(str), errors="coerce")
            bad = values.isna().to_numpy()
            if bad.any():
                pos = int(np.flatnonzero(bad)[0])
                raise KittiFormatError(
                    format_problem(self.where(pos), col, table[col].iloc[pos], "a number")
                )
            table[col] = values.astype(np.float64)
        return table


def _finish(
    table: pd.DataFrame,
    row_frames: np.ndarray | pd.Categorical,
    frames: Sequence[str],
    buffer: _Buffer,
    *,
    require_score: bool,
    name: str,
    literal: Sequence[str] = (),
) -> pd.DataFrame:
    if not isinstance(row_frames, pd.Categorical):
        row_frames = pd.Categorical(row_frames, categories=sorted(frames))
    table.insert(0, "frame", row_frames)
    for col, value in PLACEHOLDERS.items():
        if col in table and col not in literal:
            values = table[col].to_numpy()
            table[col] = np.where(values == value, np.nan, values)
    if "score" not in table:
        table["score"] = np.nan
    return check_rows(table, require_score=require_score, name=name, where=buffer.where)


def _frame_files(path: PathLike, frames) -> tuple[list[str], _Buffer]:
    """The sorted frames and one buffer of their files; every requested frame needs one."""
    wanted = _frame_set(frames)
    members = read_members(path, None if wanted is None else set(wanted))
    if wanted is not None:
        missing = [f for f in wanted if f not in members]
        if missing:
            raise KittiFormatError(
                f"{path}: no file for frame {missing[0]} ({len(missing)} requested frame(s) "
                f"missing); expected {missing[0]}.txt"
            )
    order = sorted(members)
    return order, _Buffer([members[f][1] for f in order], [members[f][0] for f in order])


def _read_per_frame(
    path: PathLike, frames, names: Sequence[str], *, require_score: bool, literal=()
) -> pd.DataFrame:
    order, buffer = _frame_files(path, frames)
    buffer.check_fields([len(names)], names)
    table = buffer.parse(names, [c for c in names if c in NUMERIC_COLUMNS])
    # the files come sorted by frame: a row's file number is its frame's code
    row_frames = pd.Categorical.from_codes(buffer.row_blob, categories=order)
    return _finish(
        table,
        row_frames,
        order,
        buffer,
        require_score=require_score,
        name=str(path),
        literal=literal,
    )


def _open_text(path: PathLike) -> bytes:
    path = Path(path)
    data = read_regular(path, "a text file")
    return decompress(path, data) if data[:2] == b"\x1f\x8b" else data


def read_frame_list(path: PathLike) -> list[str]:
    """Read a split file (one six-digit frame id a line), e.g. KITTI's ``val.txt``.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from valid_sklearn.io import read_frame_list
    >>> f = pathlib.Path(tempfile.mkdtemp()) / "val.txt"
    >>> _ = f.write_text("000001\\n000002")
    >>> read_frame_list(f)
    ['000001', '000002']
    """
    buffer = _Buffer([_open_text(path)], [str(path)])  # text only, errors name the line
    frames = buffer.data.decode().split()
    if not frames:  # a run on no frame would report nothing, not fail
        raise KittiFormatError(f"{path}: no frame id; expected one six-digit frame id a line")
    for i, f in enumerate(frames):
        if not is_frame_id(f):
            raise KittiFormatError(
                format_problem(f"{path} entry {i + 1}", "frame", f, "a six-digit frame id")
            )
    return frames


def _check_frame_ids(frames: Iterable[str], name: str) -> list[str]:
    frames = sorted({str(f) for f in frames})
    bad = [f for f in frames if not is_frame_id(f)]
    if bad:
        raise KittiFormatError(
            f"{name}: got frame id {bad[0]!r}; expected six-digit frame ids (they name the "
            "files written)"
        )
    return frames
