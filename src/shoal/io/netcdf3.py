"""NetCDF-3 files (the classic format, 64-bit offsets) written and read with numpy alone.

``shoal run`` writes ``timeseries.nc`` and the report reads it back; doing
both through xarray cost about a second of imports per run (xarray, pandas
and, where installed, dask).  This module writes exactly the file layout the
format specifies (the "NetCDF Classic and 64-bit Offset Format" of Unidata)
for fixed-size variables: no record (unlimited) dimension, types char, int
and double.  For the same variables a file holds what xarray's ``scipy``
engine writes (dimensions, types, attributes and the bytes of every
variable; the variables may come in another order); ``xarray.open_dataset``
and any netCDF library read it.

A variable is ``(dims, data, attrs)``; strings are stored as char arrays
along a ``string<N>`` dimension with ``_Encoding = "utf-8"``, floats carry
``_FillValue = NaN``, and 64-bit integers are stored as 32-bit ones, as
xarray encodes them.  :func:`read` returns the raw variables (char arrays
decoded back to strings).
"""

from __future__ import annotations

import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np

#: Magic bytes of a 64-bit offset file (CDF-2).
MAGIC: Final = b"CDF\x02"
_DIMENSION, _VARIABLE, _ATTRIBUTE = 10, 11, 12
_CHAR, _INT, _DOUBLE = 2, 4, 6
_BYTE, _SHORT, _FLOAT = 1, 3, 5
#: big-endian numpy types of the netCDF-3 types
_DTYPES: Final = {_BYTE: ">i1", _CHAR: "S1", _SHORT: ">i2", _INT: ">i4", _FLOAT: ">f4", _DOUBLE: ">f8"}


@dataclass(frozen=True)
class Variable:
    """One variable: dimension names, values, attributes."""

    dims: tuple[str, ...]
    data: np.ndarray
    attrs: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Dataset:
    """The content of a file: dimension sizes, variables and global attributes, in file order."""

    dims: dict[str, int]
    variables: dict[str, Variable]
    attrs: dict[str, Any] = field(default_factory=dict)


# ------------------------------------------------------------------------------------------- writing


def encode(variables: Mapping[str, Variable]) -> dict[str, Variable]:
    """The variables as stored: strings as char arrays (``string<N>``), int64 as int32, ``_FillValue`` on floats."""
    out: dict[str, Variable] = {}
    for name, var in variables.items():
        data = np.asarray(var.data)
        attrs = dict(var.attrs)
        dims = tuple(var.dims)
        if data.dtype.kind in "US" or data.dtype == object:
            raw = [str(x).encode("utf-8") for x in data.ravel()]
            width = max([len(b) for b in raw] + [1])
            data = np.array(raw, dtype=f"S{width}").reshape(data.shape)
            data = data.view("S1").reshape((*data.shape, width))
            dims = (*dims, f"string{width}")
            attrs["_Encoding"] = "utf-8"
        elif data.dtype.kind in "iu":
            if data.size and (data.min() < np.iinfo(np.int32).min or data.max() > np.iinfo(np.int32).max):
                raise ValueError(f"variable {name!r} does not fit a netCDF-3 int")
            data = data.astype(">i4")
        elif data.dtype.kind == "f":
            data = data.astype(">f8")
            attrs.setdefault("_FillValue", np.nan)
        else:
            raise TypeError(f"variable {name!r}: no netCDF-3 type for {data.dtype}")
        out[name] = Variable(dims, data, attrs)
    return out


def _pad(n: int) -> int:
    return -n % 4


def _name(text: str) -> bytes:
    raw = text.encode("utf-8")
    return struct.pack(">i", len(raw)) + raw + b"\0" * _pad(len(raw))


def _attr(name: str, value: Any) -> bytes:
    if isinstance(value, str | bytes):
        raw = value.encode("utf-8") if isinstance(value, str) else value
        return _name(name) + struct.pack(">ii", _CHAR, len(raw)) + raw + b"\0" * _pad(len(raw))
    arr = np.atleast_1d(np.asarray(value))
    if arr.dtype.kind == "f":
        kind, data = _DOUBLE, arr.astype(">f8")
    elif arr.dtype.kind in "iu":
        kind, data = _INT, arr.astype(">i4")
    else:
        raise TypeError(f"attribute {name!r}: no netCDF-3 type for {arr.dtype}")
    raw = data.tobytes()
    return _name(name) + struct.pack(">ii", kind, arr.size) + raw + b"\0" * _pad(len(raw))


def _attrs(attrs: Mapping[str, Any]) -> bytes:
    if not attrs:
        return b"\0" * 8
    return struct.pack(">ii", _ATTRIBUTE, len(attrs)) + b"".join(_attr(k, v) for k, v in attrs.items())


def _type_of(data: np.ndarray) -> int:
    return {"S": _CHAR, "i": _INT, "f": _DOUBLE}[data.dtype.kind]


def to_bytes(dims: Mapping[str, int], variables: Mapping[str, Variable], attrs: Mapping[str, Any]) -> bytes:
    """A whole file of *encoded* variables (:func:`encode`) along the dimensions ``dims`` (all fixed-size).

    Raises
    ------
    ValueError
        A variable's shape is not that of its dimensions, or a dimension has size 0 (the header's
        mark of the record dimension, which this writer does not write).
    """
    names = list(dims)
    empty = [d for d, n in dims.items() if n == 0]
    if empty:  # size 0 in the header is the record (unlimited) dimension: readers would misread the file
        raise ValueError(f"dimension {empty[0]!r} has size 0: a netCDF-3 fixed-size dimension cannot be empty")
    for name, var in variables.items():
        shape = tuple(dims[d] for d in var.dims)
        if var.data.shape != shape:
            raise ValueError(f"variable {name!r}: shape {var.data.shape} is not that of its dims {shape}")
    head = [MAGIC, struct.pack(">i", 0)]
    if dims:
        head.append(struct.pack(">ii", _DIMENSION, len(dims)))
        head.extend(_name(d) + struct.pack(">i", n) for d, n in dims.items())
    else:
        head.append(b"\0" * 8)
    head.append(_attrs(attrs))
    entries = []
    for name, var in variables.items():
        ids = struct.pack(f">i{len(var.dims)}i", len(var.dims), *(names.index(d) for d in var.dims))
        entries.append((_name(name) + ids + _attrs(var.attrs) + struct.pack(">i", _type_of(var.data)), var.data.nbytes))
    size = sum(len(h) for h in head) + 8 + sum(len(e) + 4 + 8 for e, _ in entries)
    out = [*head, struct.pack(">ii", _VARIABLE, len(variables)) if variables else b"\0" * 8]
    begin = size
    for entry, nbytes in entries:
        vsize = nbytes + _pad(nbytes)
        out.append(entry + struct.pack(">iq", min(vsize, 2**32 - 1), begin))
        begin += vsize
    for var in variables.values():
        raw = np.ascontiguousarray(var.data).tobytes()
        out.append(raw + b"\0" * _pad(len(raw)))
    return b"".join(out)


# ------------------------------------------------------------------------------------------- reading


class _Reader:
    def __init__(self, buf: bytes) -> None:
        self.buf = buf
        self.pos = 0

    def ints(self, n: int = 1, fmt: str = "i") -> tuple[int, ...]:
        size = struct.calcsize(f">{fmt}") * n
        vals = struct.unpack_from(f">{n}{fmt}", self.buf, self.pos)
        self.pos += size
        return vals

    def name(self) -> str:
        (n,) = self.ints()
        raw = self.buf[self.pos : self.pos + n]
        self.pos += n + _pad(n)
        return raw.decode("utf-8")

    def values(self, kind: int, n: int) -> Any:
        dtype = np.dtype(_DTYPES[kind])
        nbytes = dtype.itemsize * n
        raw = self.buf[self.pos : self.pos + nbytes]
        self.pos += nbytes + _pad(nbytes)
        if kind == _CHAR:
            return raw.rstrip(b"\0").decode("utf-8")
        arr = np.frombuffer(raw, dtype=dtype).astype(dtype.newbyteorder("="))
        return arr[0] if arr.size == 1 else arr

    def attrs(self) -> dict[str, Any]:
        tag, n = self.ints(2)
        out = {}
        for _ in range(n if tag == _ATTRIBUTE else 0):
            key = self.name()
            kind, count = self.ints(2)
            out[key] = self.values(kind, count)
        return out


def read(path: Path | str) -> Dataset:
    """Read a netCDF-3 file (classic or 64-bit offset; fixed-size variables only).

    Raises
    ------
    ValueError
        The file is not netCDF-3, is cut short, or has a record dimension.
    """
    try:
        return _read(path)
    except (struct.error, IndexError, KeyError, UnicodeDecodeError) as exc:  # a header cut short or garbled
        raise ValueError(f"{path}: not a whole netCDF-3 file ({exc})") from None


def _read(path: Path | str) -> Dataset:
    buf = Path(path).read_bytes()
    if buf[:3] != b"CDF" or buf[3] not in (1, 2):
        raise ValueError(f"{path}: not a netCDF-3 file")
    offset_fmt = "q" if buf[3] == 2 else "i"
    r = _Reader(buf)
    r.pos = 4
    (numrecs,) = r.ints()
    tag, n = r.ints(2)
    dims: dict[str, int] = {}
    for _ in range(n if tag == _DIMENSION else 0):
        key = r.name()
        (size,) = r.ints()
        if size == 0:
            raise ValueError(f"{path}: record dimensions are not supported")
        dims[key] = size
    attrs = r.attrs()
    tag, n = r.ints(2)
    names = list(dims)
    variables: dict[str, Variable] = {}
    for _ in range(n if tag == _VARIABLE else 0):
        key = r.name()
        (ndim,) = r.ints()
        var_dims = tuple(names[i] for i in r.ints(ndim)) if ndim else ()
        var_attrs = r.attrs()
        kind, _vsize = r.ints(2)
        (begin,) = r.ints(1, offset_fmt)
        shape = tuple(dims[d] for d in var_dims)
        dtype = np.dtype(_DTYPES[kind])
        count = int(np.prod(shape, dtype=np.int64))
        data = np.frombuffer(buf, dtype=dtype, count=count, offset=begin).reshape(shape)
        if kind == _CHAR and var_dims and var_dims[-1].startswith("string"):
            width = shape[-1]
            text = np.ascontiguousarray(data).view(f"S{width}").reshape(shape[:-1])
            data = np.array([b.decode("utf-8") for b in text.ravel()], dtype=object).reshape(shape[:-1])
            var_dims = var_dims[:-1]
            var_attrs.pop("_Encoding", None)
        else:
            data = data.astype(dtype.newbyteorder("="))
        variables[key] = Variable(var_dims, data, var_attrs)
    del numrecs
    return Dataset(dims, variables, attrs)


def dims_of(variables: Mapping[str, Variable], order: Sequence[str] = ()) -> dict[str, int]:
    """The dimension sizes of encoded ``variables``: ``order`` first, then in order of first use."""
    sizes: dict[str, int] = {}
    for name in order:
        for var in variables.values():
            if name in var.dims:
                sizes[name] = var.data.shape[var.dims.index(name)]
                break
    for name, var in variables.items():
        for d, n in zip(var.dims, var.data.shape, strict=True):
            if sizes.setdefault(d, n) != n:
                raise ValueError(f"variable {name!r}: dimension {d!r} has size {n}, elsewhere {sizes[d]}")
    return sizes
