"""Reading the files of a KITTI folder or archive: folders, ``.zip`` and ``.tar(.gz)``
streamed once with bounds on what compressed data may unpack to, and gzip files.

Every member is checked by name (``NNNNNN.txt``; near misses are refused, never skipped)
and a damaged archive is an error naming it, never a partial read.
"""

from __future__ import annotations

import gzip
import io
import os
import re
import tarfile
import zipfile
import zlib
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np

from ..tables import KittiFormatError

__all__ = ["INFLATION_FLOOR", "MAX_INFLATION", "decompress", "read_members", "read_regular"]

PathLike = str | os.PathLike

_FRAME_FILE = re.compile(r"(?:^|/)(\d{6})\.txt$")
#: Names that look like frame files but are not ``NNNNNN.txt``: refused, never skipped.
_NEAR_FRAME_FILE = re.compile(r"(?:^|/)\d+\.txt$", re.IGNORECASE)
#: What a broken archive or compressed file raises while it is read.
_ARCHIVE_ERRORS = (
    tarfile.TarError,
    zipfile.BadZipFile,
    zlib.error,
    EOFError,
    gzip.BadGzipFile,
    KeyError,
    NotImplementedError,
    RuntimeError,  # zipfile: an encrypted member without a password
)


#: gzip data may unpack to at most this many times its size (plus the floor below): KITTI
#: text compresses about 5-15x, a file of spaces 1000x.
MAX_INFLATION, INFLATION_FLOOR = 100, 64 << 20


def decompress(path: Path, data: bytes) -> bytes:
    """gzip data in full, or a KittiFormatError naming the file (truncated, corrupt, or
    unpacking to far more than a result file of its size holds)."""
    limit = MAX_INFLATION * len(data) + INFLATION_FLOOR
    out, rest = [], data
    size = 0
    try:
        while rest:  # member by member (concatenated gzip files are one stream)
            inflater = zlib.decompressobj(wbits=31)
            while True:
                chunk = inflater.decompress(rest, limit + 1 - size)
                size += len(chunk)
                out.append(chunk)
                if size > limit:
                    raise KittiFormatError(
                        f"{path}: gzip data unpacks to more than {limit} bytes from "
                        f"{len(data)}; expected a result file (at most {MAX_INFLATION}x)"
                    )
                rest = inflater.unconsumed_tail
                if inflater.eof or not rest:
                    break
            if not inflater.eof:
                raise EOFError("compressed file ended before the end-of-stream marker")
            rest = inflater.unused_data
    except (OSError, EOFError, zlib.error) as exc:
        raise KittiFormatError(
            f"{path}: truncated or corrupt gzip data ({exc}); expected a complete .gz file"
        ) from exc
    return b"".join(out)


def _ustar_index(data: bytes) -> list[tuple[str, int, int]] | None:
    """(name, data offset, size) of every regular file of a plain ustar archive, or None.

    One cheap pass follows the sizes from header to header; the headers are then checked
    together with numpy (type, magic, checksum). Any other member type (links, long names,
    pax headers), a bad checksum or a missing end marker returns None, and :mod:`tarfile`
    reads the archive instead.
    """
    offsets, sizes, pos, end = [], [], 0, len(data) - 512
    while pos <= end:
        if data[pos] == 0:  # no name: the end-of-archive marker (checked below)
            break
        try:
            size = int(data[pos + 124 : pos + 136].rstrip(b" \0") or b"0", 8)
        except ValueError:
            return None
        offsets.append(pos)
        sizes.append(size)
        pos += 512 + -(-size // 512) * 512
    else:
        return None
    if pos + 1024 > len(data) or data[pos : pos + 1024].strip(b"\0"):
        return None
    if not offsets:
        return []
    # headers start on 512-byte blocks: gather them as rows of the block view
    blocks = np.frombuffer(data, dtype=np.uint8, count=len(data) // 512 * 512).reshape(-1, 512)
    heads = blocks[np.asarray(offsets) // 512]
    kind = heads[:, 156]
    if not (np.isin(kind, list(b"05\0")).all() and (heads[:, 257:262] == list(b"ustar")).all()):
        return None
    stored = [int(data[o + 148 : o + 156].strip(b" \0") or b"0", 8) for o in offsets]
    computed = heads.sum(axis=1, dtype=np.int64) - heads[:, 148:156].sum(axis=1) + 8 * 32
    if not np.array_equal(computed, np.asarray(stored)):
        return None
    names = np.frombuffer(heads[:, :100].tobytes(), dtype="S100")
    prefixes = np.frombuffer(heads[:, 345:500].tobytes(), dtype="S155")
    return [
        (_ustar_name(pre, name), o + 512, size)
        for name, pre, o, size, k in zip(names, prefixes, offsets, sizes, kind.tolist())
        if k != ord("5")
    ]


def _ustar_name(prefix: bytes, name: bytes) -> str:
    prefix, name = prefix.split(b"\0", 1)[0], name.split(b"\0", 1)[0]
    return (prefix + b"/" + name if prefix else name).decode("utf-8", "replace")


def read_regular(path: Path, expected: str) -> bytes:
    """A regular file's bytes: a pipe would block, a device (``/dev/zero``) never end."""
    import stat

    try:
        mode = os.stat(path).st_mode
    except OSError as exc:
        raise KittiFormatError(f"{path}: {exc.strerror or exc}; expected {expected}") from exc
    if not stat.S_ISREG(mode):
        kind = "a folder" if stat.S_ISDIR(mode) else "a pipe or device"
        raise KittiFormatError(f"{path}: {kind}, not a regular file; expected {expected}")
    return path.read_bytes()


def _tar_members(path: Path) -> Iterable[tuple[str, Callable[[], bytes]]]:
    """Every file member of a tar (plain or gzip), links resolved; the archive read in full."""
    data = path.read_bytes()
    if data[:2] == b"\x1f\x8b":
        data = decompress(path, data)
    elif data[:3] == b"BZh" or data[:6] == b"\xfd7zXZ\x00":
        data = tarfile.open(fileobj=io.BytesIO(data)).fileobj.read()  # bz2 / xz, in full
    fast = _ustar_index(data)
    if fast is not None:
        for name, start, size in fast:
            yield name, lambda start=start, size=size: data[start : start + size]
        return
    tf = tarfile.open(fileobj=io.BytesIO(data), mode="r:")
    infos = tf.getmembers()
    # a tar cut at a member boundary reads as a shorter archive: demand its end marker
    end = max((m.offset_data + -(-m.size // 512) * 512 for m in infos), default=0)
    if len(data) < end + 1024 or data[end : end + 1024].strip(b"\0"):
        raise KittiFormatError(
            f"{path}: the tar archive ends without its end-of-archive marker; expected a "
            "complete archive (truncated?)"
        )
    for info in infos:
        if info.isfile() or info.islnk() or info.issym():
            yield info.name, lambda info=info: _tar_read(path, tf, info)
        elif not info.isdir():
            yield info.name, lambda info=info: _refuse_member(path, info.name)


def _tar_read(path: Path, tf: tarfile.TarFile, info: tarfile.TarInfo) -> bytes:
    try:
        f = tf.extractfile(info)
    except KeyError as exc:
        raise KittiFormatError(
            f"{path}:{info.name}: a link to {info.linkname!r}, which is not in the archive; "
            "expected a file or a link to one"
        ) from exc
    if f is None:
        _refuse_member(path, info.name)
    return f.read()


def _refuse_member(path: Path, name: str) -> bytes:
    raise KittiFormatError(f"{path}:{name}: not a regular file; expected a NNNNNN.txt file")


def read_members(path: PathLike, wanted: set[str] | None = None) -> dict[str, tuple[str, bytes]]:
    """frame -> (name used in messages, file bytes) for the ``NNNNNN.txt`` files in ``path``.

    Only frames in ``wanted`` are read (all when None); archives are streamed once.
    """
    path = Path(path)
    found: dict[str, tuple[str, bytes]] = {}
    misnamed: list[str] = []
    is_dir = path.is_dir()
    prefix = f"{path}{os.sep}" if is_dir else f"{path}:"

    def add(member: str, read: Callable[[], bytes]) -> None:
        m = _FRAME_FILE.search(member)
        if m is None and _NEAR_FRAME_FILE.search(member):
            misnamed.append(member)
        if m is None or (wanted is not None and m.group(1) not in wanted):
            return
        frame = m.group(1)
        where = prefix + member
        if frame in found:
            raise KittiFormatError(
                f"{where}: frame {frame} appears twice (also {found[frame][0]}); expected one "
                "file per frame"
            )
        found[frame] = (where, read())

    try:
        if is_dir:
            for entry in sorted(os.scandir(path), key=lambda e: e.name):
                if entry.is_file():
                    add(entry.name, Path(entry.path).read_bytes)
                elif _FRAME_FILE.search(entry.name):  # a frame's name on no readable file
                    kind = "a folder" if entry.is_dir() else "a dangling link or no file"
                    raise KittiFormatError(
                        f"{path}{os.sep}{entry.name}: {kind}; expected a frame's text file"
                    )
        elif path.is_file() and zipfile.is_zipfile(path):
            with zipfile.ZipFile(path) as zf:
                for info in zf.infolist():
                    if not info.is_dir():
                        add(info.filename, lambda info=info: zf.read(info))
        elif path.is_file() and path.name.endswith((".tar.gz", ".tgz", ".tar")):
            for name, read in _tar_members(path):
                add(name, read)
        elif not path.exists():
            raise KittiFormatError(
                f"{path}: no such file or folder; expected a folder of "
                "NNNNNN.txt files, a .zip or a .tar.gz (or, for 2D detections, a one-list "
                "file: --camera NAME=list:PATH, --det-format list)"
            )
        else:
            raise KittiFormatError(
                f"{path}: not a folder, .zip or .tar.gz; expected one of "
                "those holding NNNNNN.txt files (or, for 2D detections, a one-list "
                "file: --camera NAME=list:PATH, --det-format list)"
            )
    except _ARCHIVE_ERRORS as exc:
        raise KittiFormatError(
            f"{path}: truncated or corrupt archive ({type(exc).__name__}: {exc}); expected a "
            "complete .zip or .tar.gz"
        ) from exc
    if misnamed:
        raise KittiFormatError(
            f"{path}: {len(misnamed)} file(s) look like frames but are not named NNNNNN.txt "
            f"(six digits, lower-case .txt): {', '.join(misnamed[:5])}; expected six-digit names"
        )
    if not found and wanted is not None:
        some = ", ".join(sorted(wanted)[:3])
        raise KittiFormatError(
            f"{path}: none of the {len(wanted)} requested frames ({some}"
            f"{', ...' if len(wanted) > 3 else ''}) has a file here; expected NNNNNN.txt for "
            "each"
        )
    if not found:
        raise KittiFormatError(f"{path}: no NNNNNN.txt file found; expected KITTI per-frame files")
    return found
