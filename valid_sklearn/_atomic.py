"""Writes that are complete or absent: a temporary file or folder beside the target, renamed.

Nothing is written outside the target, and symbolic links at the target are refused rather
than followed. What is written gets the permissions a plain ``open`` or ``mkdir`` gives (the
process's umask), not the owner-only ones of :mod:`tempfile`'s files.
"""

from __future__ import annotations

import os
import secrets
import shutil
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path


def _refuse_link(path: Path) -> None:
    if path.is_symlink():
        raise FileExistsError(f"{path}: is a symbolic link; expected a plain path to write to")


def _beside(path: Path, suffix: str, make: Callable[[str], object]):
    """``(name, make(name))`` of a fresh name ``.NAME.xxxxxxxx<suffix>`` beside ``path``."""
    for _ in range(100):
        name = str(path.parent / f".{path.name}.{secrets.token_hex(4)}{suffix}")
        try:
            return name, make(name)
        except FileExistsError:
            continue
    raise FileExistsError(f"{path.parent}: no free temporary name for {path.name}")


def _new_file(path: Path) -> tuple[str, int]:
    # mode 0o666 less the umask, as open() creates files (tempfile.mkstemp's are 0o600)
    flags = os.O_RDWR | os.O_CREAT | os.O_EXCL  # as mkstemp's: no link followed, binary
    for extra in ("O_NOFOLLOW", "O_BINARY", "O_NOINHERIT", "O_CLOEXEC"):
        flags |= getattr(os, extra, 0)
    return _beside(path, ".tmp", lambda name: os.open(name, flags, 0o666))


def _new_folder(path: Path, suffix: str) -> Path:
    # mode 0o777 less the umask, as mkdir creates folders (tempfile.mkdtemp's are 0o700)
    return Path(_beside(path, suffix, lambda name: os.mkdir(name, 0o777))[0])


#: A temporary file or folder of a target this much older than now was left by a run that
#: was killed (SIGKILL, power loss); a younger one may be another run's, still writing.
STALE_SECONDS = 600


def _clear_leftovers(folder: Path, name: str) -> None:
    """Remove, and say so, what a killed earlier write of ``name`` left in ``folder``
    (``.NAME.xxxx.tmp`` / ``.old``; ``name='*'``: of any file), never anything younger than
    :data:`STALE_SECONDS`."""
    import time
    import warnings

    from .tables import ValidSklearnWarning

    now = time.time()
    stale = [
        p
        for pattern in (f".{name}.*.tmp", f".{name}.*.old")
        for p in folder.glob(pattern)
        if not p.is_symlink() and now - p.lstat().st_mtime > STALE_SECONDS
    ]
    for p in stale:
        shutil.rmtree(p, ignore_errors=True) if p.is_dir() else p.unlink(missing_ok=True)
    if stale:
        names = ", ".join(sorted(p.name for p in stale)[:3])
        warnings.warn(
            f"{folder}: removed {len(stale)} leftover(s) of an interrupted write of "
            f"{'a file' if name == '*' else name} ({names})",
            ValidSklearnWarning,
            stacklevel=4,
        )


def clear_folder_leftovers(folder: str | os.PathLike) -> None:
    """What killed writes left in ``folder`` (``.NAME.xxxx.tmp`` / ``.old`` of any file),
    removed once, for a writer of many files there (``atomic_file(..., clear=False)``)."""
    _clear_leftovers(Path(folder), "*")


@contextmanager
def atomic_file(
    path: str | os.PathLike, mode: str = "wb", sync: bool = True, clear: bool = True
) -> Iterator:
    """Open a temporary file beside ``path``; it replaces ``path`` only if the block succeeds.

    ``sync=False`` skips the ``fsync`` before the rename: still complete or absent for every
    reader, but not forced to disk (a stream's per-frame files, written at sensor rate).
    ``clear=False`` skips the look for an earlier write's leftovers beside ``path`` (a scan of
    the folder: a writer of thousands of files there clears them once,
    :func:`clear_folder_leftovers`).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from valid_sklearn._atomic import atomic_file
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "out.txt"
    >>> with atomic_file(p, "w") as f:
    ...     _ = f.write("done")
    >>> p.read_text(), [q.name for q in p.parent.iterdir()]
    ('done', ['out.txt'])
    """
    path = Path(path)
    _refuse_link(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if clear:
        _clear_leftovers(path.parent, path.name)
    tmp, fd = _new_file(path)
    try:
        with os.fdopen(fd, mode) as f:
            yield f
            f.flush()
            if sync:
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def check_folder_target(path: str | os.PathLike, overwrite: bool = False) -> Path:
    """The checks :func:`atomic_folder` makes, for a caller that must refuse a target
    before long work rather than after it."""
    path = Path(path)
    _refuse_link(path)
    if path.exists() and not path.is_dir():
        raise FileExistsError(f"{path}: exists and is not a folder; expected a folder to write")
    if path.is_dir() and any(path.iterdir()) and not overwrite:
        raise FileExistsError(
            f"{path}: folder is not empty; expected an empty or new folder (pass overwrite to "
            "replace it as a whole)"
        )
    return path


@contextmanager
def atomic_folder(path: str | os.PathLike, overwrite: bool = False) -> Iterator[Path]:
    """A fresh temporary folder beside ``path``, renamed to ``path`` when the block succeeds.

    A non-empty ``path`` is refused unless ``overwrite``, which replaces the folder as a
    whole (the old one is removed only after the new one is complete); an empty folder is
    replaced. Killed half-way, the target is left as it was.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from valid_sklearn._atomic import atomic_folder
    >>> target = pathlib.Path(tempfile.mkdtemp()) / "results"
    >>> with atomic_folder(target) as tmp:
    ...     _ = (tmp / "000001.txt").write_text("")
    >>> sorted(p.name for p in target.iterdir())
    ['000001.txt']
    """
    path = check_folder_target(path, overwrite)
    path.parent.mkdir(parents=True, exist_ok=True)
    _clear_leftovers(path.parent, path.name)
    tmp = _new_folder(path, ".tmp")
    try:
        yield tmp
        if path.exists():
            old = _new_folder(path, ".old")
            os.replace(path, old / "folder")
            os.replace(tmp, path)
            shutil.rmtree(old)
        else:
            os.replace(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
