"""The wire format between the grader and its workers: JSON plus raw arrays, never pickle.

A message is one JSON header frame followed by ``header["n_arrays"]`` array
frames. A frame is a 4-byte big-endian length and that many bytes. Arrays
are written with ``numpy.lib.format.write_array(..., allow_pickle=False)``
and read back with ``allow_pickle=False``, so object arrays cannot cross and
nothing on the wire can run code when it is read.

The reading side (the grader) bounds everything it accepts: the total size
of a message, the number of arrays, the depth of the JSON, and the time it
waits (:class:`Timeout`). Anything malformed raises :class:`ProtocolError`.
"""

from __future__ import annotations

import io
import json
import os
import select
import struct
import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["Closed", "ProtocolError", "Timeout", "read_message", "write_message"]

MAX_MESSAGE_BYTES = 256 * 1024 * 1024
MAX_ARRAYS = 4096
_LEN = struct.Struct(">I")


class ProtocolError(Exception):
    """The other side sent something that is not a well-formed message."""


class Closed(ProtocolError):
    """The other side closed its end (it exited or crashed)."""


class Timeout(Exception):
    """No complete message arrived before the deadline."""


def _encode_array(a: NDArray[Any]) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.ascontiguousarray(a), allow_pickle=False)
    return buf.getvalue()


def write_message(fd: int, header: dict[str, Any], arrays: list[NDArray[Any]] = ()) -> None:  # type: ignore[assignment]
    """Write one message (blocking)."""
    head = dict(header)
    head["n_arrays"] = len(arrays)
    frames = [json.dumps(head, allow_nan=True).encode("utf-8")]
    frames += [_encode_array(a) for a in arrays]
    payload = b"".join(_LEN.pack(len(f)) + f for f in frames)
    view = memoryview(payload)
    while view:
        n = os.write(fd, view)
        view = view[n:]


def _read_exact(fd: int, n: int, deadline: float | None) -> bytes:
    chunks: list[bytes] = []
    remaining = n
    while remaining:
        if deadline is not None:
            wait = deadline - time.monotonic()
            if wait <= 0:
                raise Timeout
            ready, _, _ = select.select([fd], [], [], wait)
            if not ready:
                raise Timeout
        chunk = os.read(fd, min(remaining, 1 << 20))
        if not chunk:
            raise Closed("the other side closed the pipe")
        chunks.append(chunk)
        remaining -= len(chunk)
    return b"".join(chunks)


def _read_frame(fd: int, deadline: float | None, budget: list[int]) -> bytes:
    (n,) = _LEN.unpack(_read_exact(fd, 4, deadline))
    budget[0] -= n + 4
    if budget[0] < 0:
        msg = f"message larger than {MAX_MESSAGE_BYTES} bytes"
        raise ProtocolError(msg)
    return _read_exact(fd, n, deadline)


def _decode_array(data: bytes) -> NDArray[Any]:
    try:
        arr = np.lib.format.read_array(io.BytesIO(data), allow_pickle=False)
    except Exception as err:
        msg = f"malformed array frame ({type(err).__name__}: {err})"
        raise ProtocolError(msg) from err
    if type(arr) is not np.ndarray or arr.dtype.hasobject:
        msg = "array frame is not a plain numeric array"
        raise ProtocolError(msg)
    return arr


def read_message(
    fd: int, deadline: float | None = None, max_bytes: int = MAX_MESSAGE_BYTES
) -> tuple[dict[str, Any], list[NDArray[Any]]]:
    """Read one message; ``deadline`` is a ``time.monotonic()`` value or None (block).

    Raises
    ------
    Timeout
        If the message is not complete by ``deadline``.
    Closed
        If the pipe is closed before a complete message.
    ProtocolError
        If the message is malformed or too large.
    """
    budget = [max_bytes]
    raw = _read_frame(fd, deadline, budget)
    try:
        header = json.loads(raw.decode("utf-8"))
    except (ValueError, RecursionError) as err:
        msg = f"malformed header ({type(err).__name__})"
        raise ProtocolError(msg) from err
    if not isinstance(header, dict):
        msg = "header is not a JSON object"
        raise ProtocolError(msg)
    n = header.get("n_arrays", 0)
    if not isinstance(n, int) or not 0 <= n <= MAX_ARRAYS:
        msg = f"bad array count {n!r}"
        raise ProtocolError(msg)
    arrays = [_decode_array(_read_frame(fd, deadline, budget)) for _ in range(n)]
    return header, arrays
