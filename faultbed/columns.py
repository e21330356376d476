"""NumPy arrays to and from Arrow columns, without pyarrow's pandas bridge.

pyarrow's own conversions (``Array.to_numpy``, ``pa.array(ndarray)``, even
``pa.array(list_of_str)``) consult its pandas shim, which imports pandas on first use:
about 40 MB resident in a process that never touches a DataFrame. The online
detector's process runs within a memory budget (docs/command-line.md, "Long online
runs"), so the columns it reads and writes are converted here, through the Arrow
buffers themselves. Only what faultbed's streams carry is handled: fixed-width numbers
and booleans (missing values refused, or read as NaN in floating point where asked),
a string column holding one repeated value, and a string column that is null except
at a few rows. The values are the buffers' own
bytes; the tests compare every conversion with pyarrow's. This module imports pyarrow
only inside its functions.

Examples
--------
>>> import numpy as np
>>> col = from_numpy(np.array([1.5, 2.5, 3.5]))
>>> to_numpy(col.slice(1)).tolist()
[2.5, 3.5]
>>> to_numpy(from_numpy(np.array([True, False, True]))).tolist()
[True, False, True]
>>> repeated_string("mission-0", 2).to_pylist()
['mission-0', 'mission-0']
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["from_numpy", "repeated_string", "sparse_strings", "to_numpy"]


def _numpy_dtype(arrow_type: Any) -> np.dtype:
    import pyarrow as pa

    if pa.types.is_integer(arrow_type) or pa.types.is_floating(arrow_type):
        return np.dtype(arrow_type.to_pandas_dtype())  # a NumPy scalar type; no pandas
    raise TypeError(f"Arrow type {arrow_type} is not a fixed-width number or a boolean")


def _bits(buffer: Any, offset: int, n: int) -> np.ndarray:
    """``n`` bits of an Arrow bitmap from bit ``offset`` (least significant first)."""
    raw = np.frombuffer(buffer, dtype=np.uint8)
    return np.unpackbits(raw, count=offset + n, bitorder="little")[offset:].view(bool)


def to_numpy(column: Any, *, missing_as_nan: bool = False) -> np.ndarray:
    """The values of a numeric or boolean Arrow array or chunked array.

    One chunk of numbers without missing values gives a read-only view of its buffer
    (no copy); booleans are unpacked from their bits; several chunks are concatenated.
    With ``missing_as_nan``, missing values of a floating-point column read as NaN (as
    pyarrow's ``ChunkedArray.to_numpy`` gives them); otherwise they are refused.

    Raises
    ------
    ValueError
        When the column holds missing values that cannot be read.
    TypeError
        When its type is neither a fixed-width number nor a boolean.
    """
    import pyarrow as pa

    if isinstance(column, pa.ChunkedArray):
        if column.num_chunks == 1:
            return to_numpy(column.chunk(0), missing_as_nan=missing_as_nan)
        if column.num_chunks == 0:
            is_bool = pa.types.is_boolean(column.type)
            return np.empty(0, dtype=bool if is_bool else _numpy_dtype(column.type))
        return np.concatenate([to_numpy(c, missing_as_nan=missing_as_nan) for c in column.chunks])
    n, off = len(column), column.offset
    is_bool = pa.types.is_boolean(column.type)
    dtype = np.dtype(bool) if is_bool else _numpy_dtype(column.type)
    if n == 0:
        return np.empty(0, dtype=dtype)
    if column.null_count and not (missing_as_nan and dtype.kind == "f"):
        raise ValueError(f"column holds {column.null_count} missing values")
    validity, data = column.buffers()[:2]
    if is_bool:
        return _bits(data, off, n)
    values = np.frombuffer(data, dtype=dtype, count=n, offset=off * dtype.itemsize)
    if column.null_count:
        values = values.copy()
        values[~_bits(validity, off, n)] = np.nan
    return values


def from_numpy(values: np.ndarray, arrow_type: Any = None) -> Any:
    """A null-free Arrow array over a 1-D numeric or boolean NumPy array.

    Numbers share the (contiguous) array's memory; booleans are packed into bits.
    ``arrow_type`` defaults to the array's own type.
    """
    import pyarrow as pa

    a = np.ascontiguousarray(values)
    if a.ndim != 1:
        raise ValueError(f"from_numpy takes a 1-D array, got shape {a.shape}")
    if a.dtype == bool:
        bits = np.packbits(a, bitorder="little")
        return pa.Array.from_buffers(pa.bool_(), a.size, [None, pa.py_buffer(bits)])
    t = pa.from_numpy_dtype(a.dtype) if arrow_type is None else arrow_type
    if _numpy_dtype(t) != a.dtype:
        raise TypeError(f"array of {a.dtype} cannot be an Arrow {t} column without a cast")
    return pa.Array.from_buffers(t, a.size, [None, pa.py_buffer(a)])


def repeated_string(value: str, n: int) -> Any:
    """An Arrow string array holding ``value`` ``n`` times."""
    import pyarrow as pa

    raw = value.encode()
    if n * len(raw) >= 2**31:
        raise ValueError(f"{n} copies of a {len(raw)}-byte string exceed an Arrow string array")
    offsets = np.arange(n + 1, dtype=np.int32) * np.int32(len(raw))
    return pa.Array.from_buffers(
        pa.string(), n, [None, pa.py_buffer(offsets), pa.py_buffer(raw * n)]
    )


def sparse_strings(values: dict[int, str], n: int) -> Any:
    """An Arrow string array of ``n`` rows, null except at the rows ``values`` names.

    Examples
    --------
    >>> sparse_strings({1: "b", 3: "dd"}, 4).to_pylist()
    [None, 'b', None, 'dd']
    """
    import pyarrow as pa

    rows = sorted(values)
    if rows and not (0 <= rows[0] and rows[-1] < n):
        raise ValueError(f"sparse_strings: rows must lie in 0..{n - 1}, got {rows[0]}..{rows[-1]}")
    valid = np.zeros(n, dtype=bool)
    valid[rows] = True
    lengths = np.zeros(n, dtype=np.int64)
    encoded = [values[r].encode() for r in rows]
    lengths[rows] = [len(b) for b in encoded]
    offsets = np.concatenate([[0], np.cumsum(lengths)])
    if offsets[-1] >= 2**31:
        raise ValueError("sparse_strings: the strings exceed an Arrow string array")
    bits = np.packbits(valid, bitorder="little")
    return pa.Array.from_buffers(
        pa.string(),
        n,
        [
            pa.py_buffer(bits),
            pa.py_buffer(offsets.astype(np.int32)),
            pa.py_buffer(b"".join(encoded)),
        ],
        null_count=n - len(rows),
    )
