"""The model file's zip container: the same model in the same bytes, and the sizes its
directory and numpy headers declare checked before anything is read whole."""

from __future__ import annotations

from pathlib import Path

__all__ = ["check_inflation", "reproducible"]

#: A model file's members may unpack to at most this many times the file's size (plus
#: this floor): a damaged or crafted file must not inflate in memory.
_MAX_INFLATION, _INFLATION_FLOOR = 16, 1 << 24
#: No array of a VaLID model comes near this (the trees of 1,000 iterations with 255 leaves
#: hold about 30 MB of nodes): a larger one is refused from its header, before it is read.
_MAX_ARRAY_BYTES = 1 << 28


def reproducible(data: bytes) -> bytes:
    """The same model, the same bytes: skops numbers its objects (``__id__``) and names its
    array members after object ids, and stamps members with the time; renumbered here in
    order of appearance and dated 1980-01-01."""
    import io
    import re
    import zipfile

    ids: dict[str, str] = {}

    def number(match) -> str:
        new = ids.setdefault(match[2] or match[3], str(len(ids) + 1))
        return f'"__id__": {new}' if match[2] else f'"{new}.npy"'

    with zipfile.ZipFile(io.BytesIO(data)) as src:
        members = src.infolist()
        schema = re.sub(
            r'("__id__": (\d+))|"(\d+)\.npy"', number, src.read("schema.json").decode()
        )
        renamed = {m.filename: f"{ids.get(m.filename[:-4], m.filename[:-4])}.npy"
                   for m in members if m.filename.endswith(".npy")}  # fmt: skip
        out = io.BytesIO()
        with zipfile.ZipFile(out, "w") as dst:
            for m in sorted(members, key=lambda m: renamed.get(m.filename, m.filename)):
                body = schema.encode() if m.filename == "schema.json" else src.read(m)
                info = zipfile.ZipInfo(renamed.get(m.filename, m.filename), (1980, 1, 1, 0, 0, 0))
                info.compress_type, info.external_attr = zipfile.ZIP_DEFLATED, m.external_attr
                dst.writestr(info, body)
    return out.getvalue()


def check_inflation(path: Path) -> None:
    """Refuse, from the zip's directory and the numpy headers alone, a zip whose members
    declare more bytes than a model of its size can hold, a numpy member whose header
    declares a larger array than the member holds (numpy allocates the declared array before
    it reads a byte of it), and an array larger than any VaLID model holds."""
    import zipfile

    size = path.stat().st_size
    try:
        with zipfile.ZipFile(path) as archive:
            members = archive.infolist()
            declared = sum(i.file_size for i in members)
            limit = _MAX_INFLATION * size + _INFLATION_FLOOR
            if declared > limit:
                raise ValueError(
                    f"{path}: its members unpack to {declared} bytes, more than {limit} for a "
                    f"file of {size} bytes; expected a model written by 'valid-sklearn fit'"
                )
            for info in members:
                if info.filename.endswith(".npy"):
                    _check_npy_header(path, archive, info)
    except (zipfile.BadZipFile, OSError):
        return  # not a zip: skops says so in its own words


def _check_npy_header(path: Path, archive, info) -> None:
    import numpy as np
    from numpy.lib import format as npy

    try:
        with archive.open(info) as f:  # the header only: a few hundred bytes
            version = npy.read_magic(f)
            read = npy.read_array_header_1_0 if version == (1, 0) else npy.read_array_header_2_0
            shape, _, dtype = read(f, max_header_size=10_000)
    except Exception as exc:  # a header numpy cannot read: skops says so later in its words
        raise ValueError(
            f"{path}: member {info.filename!r} is not a numpy array ({exc}); expected a model "
            "written by 'valid-sklearn fit'"
        ) from exc
    size = int(np.prod(shape, dtype=object)) * (8 if dtype.hasobject else dtype.itemsize)
    if size > _MAX_ARRAY_BYTES:
        raise ValueError(
            f"{path}: member {info.filename!r} declares an array of {size} bytes (shape "
            f"{tuple(shape)}), more than the {_MAX_ARRAY_BYTES} any VaLID model holds; "
            "expected a model written by 'valid-sklearn fit'"
        )
    if size > info.file_size:
        raise ValueError(
            f"{path}: member {info.filename!r} declares an array of {size} bytes (shape "
            f"{tuple(shape)}) in {info.file_size}; expected a model written by "
            "'valid-sklearn fit'"
        )
