"""Writing ``.npz`` files quickly: the members that compress are deflated on every core.

An ``.npz`` file is a ZIP archive of ``NAME.npy`` members (:func:`numpy.savez`), and
deflating is the slow part of writing one: a 20 s paper run's controller states (3.2 MB)
take 30 ms at zlib level 1, and :mod:`zipfile` deflates a member as one stream, on one
core. Here a member is cut into chunks that threads deflate side by side (zlib releases the
GIL) and that join into one deflate stream, as ``pigz`` does: each chunk but the last ends
on a byte boundary (a sync flush, not the final block), and refers back only within itself.
The archive is then written with the plain ZIP headers numpy's reader (:mod:`zipfile`)
reads; one too large for them (4 GiB, 65535 members) is written by :mod:`zipfile`, with
ZIP64.

A member is deflated only if a sample of its bytes shrinks below :data:`COMPRESSED_BELOW`
of its size, and stored as is otherwise: a simulation's measured series (poses, joint
angles, currents, voltages) shrink by 4-6 % at any level, for most of the compression time.
"""

from __future__ import annotations

import io
import struct
import zipfile
import zlib
from collections.abc import Callable, Mapping
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import TypeVar

import numpy as np

from qbss_pin.utils.forking import usable_cores

#: A member is compressed when a sample of it shrinks below this fraction of its size.
COMPRESSED_BELOW = 0.85
#: Bytes sampled (at the start, the middle and the end of a member) to make that choice.
PROBE_BYTES = 3 * 4096
#: Bytes deflated by one task: small enough to share a 3 MB member between cores, large
#: enough that the back-references lost at each chunk's start cost little (0.1 % of a
#: paper run's controller states).
CHUNK_BYTES = 512 * 1024
#: zlib level: 1, the fastest; higher levels save 2-5 % of these files for 3x the time.
LEVEL = 1

_LOCAL = struct.Struct("<IHHHHHIIIHH")  # local file header, before the name
_CENTRAL = struct.Struct("<IHHHHHHIIIHHHHHII")  # central directory entry, before the name
_END = struct.Struct("<IHHHHIIH")  # end of central directory record
_DOS_DATE = (0 << 9) | (1 << 5) | 1  # 1980-01-01, the date zipfile gives (1980, 1, 1, ...)
_VERSION = 20  # "2.0": deflate
_MADE_BY = (3 << 8) | _VERSION  # on Unix
_UTF8_NAME = 0x800
_PLAIN_ZIP_LIMIT = 0xFFFFFFFF // 2  # bytes of members below which no ZIP64 field is needed

T = TypeVar("T")


def write_npz(path: str | Path, arrays: Mapping[str, np.ndarray]) -> None:
    """Write ``arrays`` to the ``.npz`` file ``path``, deflating the members that compress.

    The file is what :func:`numpy.savez_compressed` writes (one ``NAME.npy`` member per
    array, in the order given, read by :func:`numpy.load`), except that each member is
    deflated at zlib level 1 only if it compresses (see the module docstring), on every
    usable core. For a 20 s ``full`` paper run: 27 ms on two cores, instead of 55 ms with
    one deflate stream per member and 130 ms with ``savez_compressed``.

    Args:
        path: Destination file (written in place: see
            :func:`~qbss_pin.utils.atomic_io.atomic_path` for an atomic write).
        arrays: Arrays by member name (without ``.npy``).
    """
    members = [(f"{name}.npy", _npy_bytes(value)) for name, value in arrays.items()]
    if len(members) >= 0xFFFF or sum(len(data) for _, data in members) >= _PLAIN_ZIP_LIMIT:
        _write_with_zipfile(path, members)
        return
    workers = usable_cores()
    if workers == 1:
        _write_plain_zip(path, members, None)
        return
    with ThreadPoolExecutor(workers, thread_name_prefix="npz-deflate") as pool:
        _write_plain_zip(path, members, pool)


def compresses(data: memoryview | bytes) -> bool:
    """Whether ``data`` shrinks below :data:`COMPRESSED_BELOW` (judged on a sample)."""
    if len(data) <= PROBE_BYTES:
        sample = bytes(data)
    else:
        third = PROBE_BYTES // 3
        middle = len(data) // 2
        sample = b"".join((data[:third], data[middle : middle + third], data[-third:]))
    return len(zlib.compress(sample, LEVEL)) < COMPRESSED_BELOW * len(sample)


def deflate_chunk(data: memoryview | bytes, last: bool) -> bytes:
    """Raw deflate of ``data`` as one piece of a longer stream.

    Args:
        data: The bytes.
        last: Whether this piece ends the stream (its last block is the final one); any
            other piece ends on a byte boundary, where the next piece's blocks may start.
    """
    compressor = zlib.compressobj(LEVEL, zlib.DEFLATED, -zlib.MAX_WBITS)
    end = zlib.Z_FINISH if last else zlib.Z_SYNC_FLUSH
    return compressor.compress(data) + compressor.flush(end)


def _npy_bytes(value: np.ndarray) -> memoryview:
    buffer = io.BytesIO()
    np.lib.format.write_array(buffer, np.asanyarray(value), allow_pickle=False)
    return buffer.getbuffer()


def _chunks(data: memoryview) -> list[tuple[memoryview, bool]]:
    """``data`` in pieces of :data:`CHUNK_BYTES` (at least one), each with its ``last`` flag."""
    starts = range(0, max(len(data), 1), CHUNK_BYTES)
    return [(data[s : s + CHUNK_BYTES], s + CHUNK_BYTES >= len(data)) for s in starts]


def _write_plain_zip(
    path: str | Path, members: list[tuple[str, memoryview]], pool: ThreadPoolExecutor | None
) -> None:
    """Write the archive with plain ZIP headers; deflate (and CRC) in ``pool`` if given."""

    def later(function: Callable[..., T], *args: object) -> Future[T]:
        """``function(*args)`` in the pool, or now (its result ready) without one."""
        if pool is not None:
            return pool.submit(function, *args)
        done: Future[T] = Future()
        done.set_result(function(*args))
        return done

    probes = [later(compresses, data) for _, data in members]
    plans = []  # (name, data, crc future, deflated-chunk futures or None: stored)
    for (name, data), probe in zip(members, probes, strict=True):
        deflated = None
        if probe.result():
            deflated = [later(deflate_chunk, piece, last) for piece, last in _chunks(data)]
        plans.append((name, data, later(zlib.crc32, data), deflated))
    central = []
    with open(path, "wb") as out:
        for name, data, crc, deflated in plans:
            body = data if deflated is None else b"".join(f.result() for f in deflated)
            method = zipfile.ZIP_STORED if deflated is None else zipfile.ZIP_DEFLATED
            encoded, flags = _encoded_name(name)
            fields = (_VERSION, flags, method, 0, _DOS_DATE, crc.result(), len(body), len(data))
            central.append((encoded, fields, out.tell()))
            out.write(_LOCAL.pack(0x04034B50, *fields, len(encoded), 0))
            out.write(encoded)
            out.write(body)
        start = out.tell()
        for encoded, fields, offset in central:
            entry = (0x02014B50, _MADE_BY, *fields, len(encoded), 0, 0, 0, 0, 0o644 << 16, offset)
            out.write(_CENTRAL.pack(*entry))
            out.write(encoded)
        size = out.tell() - start
        out.write(_END.pack(0x06054B50, 0, 0, len(central), len(central), size, start, 0))


def _encoded_name(name: str) -> tuple[bytes, int]:
    """A member name as the ZIP format stores it, and its flag bits (UTF-8 if not ASCII)."""
    try:
        return name.encode("ascii"), 0
    except UnicodeEncodeError:
        return name.encode("utf-8"), _UTF8_NAME


def _write_with_zipfile(path: str | Path, members: list[tuple[str, memoryview]]) -> None:
    """The same archive through :mod:`zipfile` (one stream per member, ZIP64 where needed)."""
    with zipfile.ZipFile(path, "w", allowZip64=True) as archive:
        for name, data in members:
            method = zipfile.ZIP_DEFLATED if compresses(data) else zipfile.ZIP_STORED
            info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
            archive.writestr(info, data, compress_type=method, compresslevel=LEVEL)
