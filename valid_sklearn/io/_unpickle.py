"""The restricted unpickler behind result pickles: numpy arrays, numpy scalars and plain
containers only; any other global (a function, a class, ``os.system``) is refused by name
before it is called, and arrays are never larger than the bytes the file holds."""

from __future__ import annotations

import io
import pickle

import numpy as np

__all__ = ["ArraysOnly", "MIN_BOX_BYTES"]

#: The globals a pickle of numpy arrays in lists and dicts needs, and nothing else.
_ALLOWED = {
    ("numpy.core.multiarray", "scalar"),
    ("numpy._core.multiarray", "scalar"),
    ("collections", "OrderedDict"),
}
_RECONSTRUCT = {
    ("numpy.core.multiarray", "_reconstruct"),
    ("numpy._core.multiarray", "_reconstruct"),
}
#: How protocol 5 (Python 3.8's default for numpy) writes an array: its bytes in the file.
_FROMBUFFER = {("numpy.core.numeric", "_frombuffer"), ("numpy._core.numeric", "_frombuffer")}
#: The fewest bytes a box takes in a result pickle that holds its own numbers (13 of them,
#: float32 at the least): more boxes than this allows are arrays shared through the memo.
MIN_BOX_BYTES = 40
#: ``_codecs.encode`` may produce at most this many times the file's bytes (plus the floor).
_ENCODE_FACTOR, _ENCODE_FLOOR = 4, 1 << 20


def _nbytes(shape, dtype) -> int:
    shape = (shape,) if isinstance(shape, int) else tuple(shape)
    if not all(isinstance(n, int) and n >= 0 for n in shape):
        raise pickle.UnpicklingError(f"refused numpy array of shape {shape!r}")
    return int(np.prod(shape, dtype=object)) * np.dtype(dtype).itemsize


def _ndarray(shape, dtype=float, buffer=None, offset=0, strides=None, order=None):
    """``numpy.ndarray(...)`` called from the file: a view of bytes the file holds. A shape
    without data would allocate on the file's word, so it is admitted only when empty."""
    need = _nbytes(shape, _plain_dtype(dtype))
    have = 0 if buffer is None else len(memoryview(buffer).cast("B")) - int(offset)
    if need > max(have, 0):
        raise pickle.UnpicklingError(
            f"refused numpy.ndarray of shape {shape!r}: {need} bytes declared, {have} given"
        )
    return np.ndarray(shape, dtype, buffer, offset, strides, order)


def _empty_array(subtype, shape, dtype):
    """numpy's ``_reconstruct`` as numpy's own pickles call it: an empty placeholder whose
    contents come with its state (and are checked against its shape). A shape declared here
    would be allocated before any data is read, so only ``(0,)`` is admitted."""
    if subtype not in (np.ndarray, _ndarray) or tuple(shape) != (0,):
        raise pickle.UnpicklingError(f"refused numpy _reconstruct of shape {shape!r}")
    return np.ndarray.__new__(np.ndarray, (0,), dtype)


def _from_buffer(buffer, dtype, shape, order="C"):
    """numpy's protocol-5 ``_frombuffer``: the array of bytes in the file (its size is the
    buffer's; the shape must match it)."""
    array = np.frombuffer(buffer, dtype=_plain_dtype(dtype))
    if _nbytes(shape, array.dtype) != array.nbytes:
        raise pickle.UnpicklingError(f"refused array of shape {shape!r} for {array.nbytes} bytes")
    return array.reshape(shape, order=order)


def _plain_dtype(spec, align=False, copy=False):
    """``numpy.dtype`` for numbers, strings and objects (an object array's contents are
    unpickled by the same rules, and only class names may be objects, as strings)."""
    dt = spec if isinstance(spec, np.dtype) else np.dtype(spec, align, copy)
    if dt.fields is not None or dt.subdtype is not None:
        raise pickle.UnpicklingError(f"refused numpy dtype {spec!r} (structured)")
    return dt


def _no_bytes(*args) -> bytes:
    """Protocol 2 writes an empty ``bytes`` as a call of ``bytes()``; anything else (such
    as ``bytes(10**10)``, which would allocate 10 GB) is refused."""
    if args:
        raise pickle.UnpicklingError("refused global bytes with arguments")
    return b""


class ArraysOnly(pickle.Unpickler):
    """The Python docs' "Restricting Globals" pattern, for numpy arrays in containers."""

    def __init__(self, data: bytes):
        self._file = io.BytesIO(data)
        super().__init__(self._file)
        self.encode_budget = _ENCODE_FACTOR * len(data) + _ENCODE_FLOOR

    def rest(self) -> int:
        """Bytes left after the pickle's STOP."""
        return len(self._file.getbuffer()) - self._file.tell()

    def latin1_bytes(self, text: str, encoding: str = "latin1") -> bytes:
        """What protocol-2 pickles (mmcv, mmengine) call ``_codecs.encode`` for: the bytes
        of a numpy array, written as a latin-1 string. Only that codec is admitted, and
        only as many bytes as a file of this size can hold (the memo can repeat a call)."""
        if not isinstance(text, str) or encoding.replace("-", "").lower() != "latin1":
            raise pickle.UnpicklingError(f"refused _codecs.encode with encoding {encoding!r}")
        self.encode_budget -= len(text)
        if self.encode_budget < 0:
            raise pickle.UnpicklingError(
                "refused _codecs.encode: more bytes than the file could hold (its memo repeats "
                "a string)"
            )
        return text.encode("latin1")

    def find_class(self, module: str, name: str):
        if (module, name) == ("_codecs", "encode"):
            return self.latin1_bytes
        if (module, name) in (("__builtin__", "bytes"), ("builtins", "bytes")):
            return _no_bytes
        if (module, name) in _RECONSTRUCT:
            return _empty_array
        if (module, name) in _FROMBUFFER:
            return _from_buffer
        if (module, name) == ("numpy", "ndarray"):
            return _ndarray
        if (module, name) == ("numpy", "dtype"):
            return _plain_dtype
        if (module, name) not in _ALLOWED:
            raise pickle.UnpicklingError(f"refused global {module}.{name}")
        return super().find_class(module, name)
