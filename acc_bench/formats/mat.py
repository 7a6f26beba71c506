"""MATLAB recordings: ``.mat`` v5 (scipy.io) and v7.3 (HDF5, h5py).

Each channel is a numeric vector variable (``--map`` names the variable); a v7.3 file is read
slice by slice from disk, a v5 file is loaded whole (the format has no partial reads).  The rate
is taken from a scalar variable ``fs_hz``, ``fs`` or ``Fs`` when the file has one; a channel's
unit from a char variable ``<name>_unit`` when present.
"""

from __future__ import annotations

from typing import Any, Iterator, Sequence

import numpy as np

from ..errors import DataError
from .base import CHUNK_SAMPLES, ChannelInfo, Recording, slices

#: Scalar variables that carry the sample rate, Hz.
RATE_VARIABLES = ("fs_hz", "fs", "Fs")
#: The 116-byte text header every MAT file starts with.
MAT_MAGIC = b"MATLAB"


def is_v73(path: str) -> bool:
    """True for a v7.3 MAT file (an HDF5 file behind the 512-byte MAT header)."""
    with open(path, "rb") as fh:
        head = fh.read(520)
    return head[512:520] == b"\x89HDF\r\n\x1a\n"


def _vector(name: str, value: Any, path: str) -> np.ndarray | None:
    arr = np.asarray(value)
    if arr.dtype.kind not in "fiu" or arr.size < 2:
        return None
    if arr.ndim > 1 and sorted(arr.shape)[-2] != 1:
        return None  # a matrix is not a channel
    return arr.reshape(-1)


class Mat5Recording(Recording):
    kind = "mat5"

    def __init__(self, path: str) -> None:
        super().__init__(path)
        import scipy.io

        try:
            raw = scipy.io.loadmat(path, squeeze_me=True, chars_as_strings=True)
        except (ValueError, TypeError, OSError, NotImplementedError) as exc:
            raise DataError(f"{path}: not a readable MAT v5 file ({str(exc).splitlines()[0]})") from None
        self._vars = {k: v for k, v in raw.items() if not k.startswith("__")}
        self._data: dict[str, np.ndarray] = {}
        for k, v in self._vars.items():
            vec = _vector(k, v, path)
            if vec is not None:
                self._data[k] = vec.astype(np.float64)
        self.file_rate_hz = self._rate()

    def _rate(self) -> float | None:
        for k in RATE_VARIABLES:
            if k in self._vars and np.size(self._vars[k]) == 1:
                return float(np.asarray(self._vars[k]).reshape(-1)[0])
        return None

    def _unit(self, name: str) -> str:
        v = self._vars.get(f"{name}_unit")
        return str(v) if isinstance(v, str) else ""

    def channels(self) -> dict[str, ChannelInfo]:
        return {k: ChannelInfo(k, self._unit(k), len(v), self.file_rate_hz) for k, v in self._data.items()}

    def chunks(self, names: Sequence[str], size: int = CHUNK_SAMPLES) -> Iterator[dict[str, np.ndarray]]:
        n = min(len(self._data[k]) for k in names)
        for a, b in slices(n, size):
            yield {k: self._data[k][a:b] for k in names}


class Mat73Recording(Recording):
    kind = "mat73"

    def __init__(self, path: str) -> None:
        super().__init__(path)
        import h5py

        try:
            self._f = h5py.File(path, "r")
        except OSError as exc:
            raise DataError(f"{path}: not a readable MAT v7.3 file ({str(exc).splitlines()[0]})") from None
        self._data: dict[str, Any] = {}
        self._units: dict[str, str] = {}
        scalars: dict[str, float] = {}
        for k, d in self._f.items():
            if not isinstance(d, h5py.Dataset) or d.dtype.kind not in "fiu":
                continue
            cls = d.attrs.get("MATLAB_class", b"")
            cls = cls.decode() if isinstance(cls, bytes) else str(cls)
            if cls == "char":
                self._units[k] = "".join(chr(c) for c in np.asarray(d[()]).reshape(-1))
                continue
            if d.size == 1:
                scalars[k] = float(np.asarray(d[()]).reshape(-1)[0])
            elif d.ndim <= 2 and (d.ndim == 1 or min(d.shape) == 1):
                self._data[k] = d
        self.file_rate_hz = next((scalars[k] for k in RATE_VARIABLES if k in scalars), None)

    def channels(self) -> dict[str, ChannelInfo]:
        return {k: ChannelInfo(k, self._units.get(f"{k}_unit", ""), int(d.size), self.file_rate_hz)
                for k, d in self._data.items()}

    def _read(self, name: str, a: int, b: int) -> np.ndarray:
        d = self._data[name]
        if d.ndim == 1:
            return np.asarray(d[a:b], dtype=np.float64)
        return np.asarray(d[:, a:b] if d.shape[0] == 1 else d[a:b, :], dtype=np.float64).reshape(-1)

    def chunks(self, names: Sequence[str], size: int = CHUNK_SAMPLES) -> Iterator[dict[str, np.ndarray]]:
        n = min(int(self._data[k].size) for k in names)
        for a, b in slices(n, size):
            yield {k: self._read(k, a, b) for k in names}

    def close(self) -> None:
        self._f.close()


def open_mat(path: str) -> Recording:
    """The MAT file at ``path`` as a recording (v7.3 or v5 by its content)."""
    return Mat73Recording(path) if is_v73(path) else Mat5Recording(path)
