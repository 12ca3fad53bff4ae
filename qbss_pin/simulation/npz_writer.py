"""Writing ``.npz`` files quickly: the members that compress are deflated on every core.

An ``.npz`` file is a ZIP archive of ``NAME.npy`` members (:func:`numpy.savez`), and
deflating is the slow part of writing one: a 20 s paper run's controller states (3.2 MB)
take 27 ms at zlib level 1, and :mod:`zipfile` deflates a member as one stream, on one
core. Here:

- a member is deflated by zlib-ng (``zlib_codec``): the same deflate format, 3x faster at
  level 1, its CRC 4x faster (the standard library's zlib where zlib-ng is not installed);
- it is cut into chunks that threads deflate side by side (both release the GIL) and that
  join into one deflate stream, as ``pigz`` does: each chunk but the last ends on a byte
  boundary (a sync flush, not the final block), and refers back only within itself;
- an array's bytes are read where they are, not copied into a ``.npy`` buffer first;
- the archive is written with the plain ZIP headers numpy's reader (:mod:`zipfile`)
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
from typing import NamedTuple, TypeVar

import numpy as np
from numpy.lib import format as npy_format

from qbss_pin.utils.forking import usable_cores

try:  # the same deflate streams as zlib's, any zlib inflates them (numpy.load does)
    from zlib_ng import zlib_ng as zlib_codec
except ImportError:  # pragma: no cover - zlib-ng is a dependency; a bare install still works
    zlib_codec = zlib

#: A member is compressed when a sample of it shrinks below this fraction of its size.
COMPRESSED_BELOW = 0.85
#: Bytes sampled (at the start, the middle and the end of a member) to make that choice.
PROBE_BYTES = 3 * 4096
#: Bytes deflated by one task: small enough to share a 3 MB member between cores, large
#: enough that the back-references lost at each chunk's start cost little (0.1 % of a
#: paper run's controller states).
CHUNK_BYTES = 512 * 1024
#: Deflate level: 1, the fastest; zlib-ng's level 2 (or zlib's level 1) makes a paper run's
#: file 4 % smaller for 1.7x (3x) the time.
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


class _Member(NamedTuple):
    """One ``NAME.npy`` member: its ``.npy`` header, then the array's bytes (not copied)."""

    name: str
    header: bytes
    data: memoryview

    @property
    def size(self) -> int:
        """Bytes of the ``.npy`` file."""
        return len(self.header) + len(self.data)


def write_npz(path: str | Path, arrays: Mapping[str, np.ndarray]) -> None:
    """Write ``arrays`` to the ``.npz`` file ``path``, deflating the members that compress.

    The file is what :func:`numpy.savez_compressed` writes (one ``NAME.npy`` member per
    array, in the order given, read by :func:`numpy.load`), except that each member is
    deflated at level 1 only if it compresses (see the module docstring), on every usable
    core. For a 20 s ``full`` paper run: 12 ms on two cores, instead of 32 ms with zlib,
    55 ms with one zlib stream per member and 130 ms with ``savez_compressed``.

    Args:
        path: Destination file (written in place: see
            :func:`~qbss_pin.utils.atomic_io.atomic_path` for an atomic write).
        arrays: Arrays by member name (without ``.npy``).
    """
    members = [_member(f"{name}.npy", value) for name, value in arrays.items()]
    if len(members) >= 0xFFFF or sum(m.size for m in members) >= _PLAIN_ZIP_LIMIT:
        _write_with_zipfile(path, members)
        return
    workers = usable_cores()
    if workers == 1:
        _write_plain_zip(path, members, None)
        return
    # threads of this save only: a process with threads may no longer fork its workers
    with ThreadPoolExecutor(workers, thread_name_prefix="npz-deflate") as pool:
        _write_plain_zip(path, members, pool)


def warm_up() -> None:
    """Let a thread per core deflate once, as a save would (about 1 ms of work).

    The threads end with it; what stays is the memory zlib-ng's streams and their output
    took in the threads' own heaps, which the C library keeps for the next threads: the
    first save of a process no longer waits for the system to provide it. ``qbss-pin
    serve``'s spare child does it while it waits (a served run's save: 22 -> 17 ms).
    """
    workers = usable_cores()
    if workers > 1:
        sample = np.arange(CHUNK_BYTES // 8, dtype=np.float64).tobytes()  # deflates to 30 %
        pieces = [sample] * (2 * workers)
        with ThreadPoolExecutor(workers, thread_name_prefix="npz-deflate") as pool:
            list(pool.map(deflate_chunk, pieces, [True] * len(pieces)))


def compresses(data: memoryview | bytes) -> bool:
    """Whether ``data`` shrinks below :data:`COMPRESSED_BELOW` (judged on a sample)."""
    if len(data) <= PROBE_BYTES:
        sample = bytes(data)
    else:
        third = PROBE_BYTES // 3
        middle = len(data) // 2
        sample = b"".join((data[:third], data[middle : middle + third], data[-third:]))
    return len(zlib_codec.compress(sample, LEVEL)) < COMPRESSED_BELOW * len(sample)


def deflate_chunk(data: memoryview | bytes, last: bool) -> bytes:
    """Raw deflate of ``data`` as one piece of a longer stream.

    Args:
        data: The bytes.
        last: Whether this piece ends the stream (its last block is the final one); any
            other piece ends on a byte boundary, where the next piece's blocks may start.
    """
    compressor = zlib_codec.compressobj(LEVEL, zlib_codec.DEFLATED, -zlib_codec.MAX_WBITS)
    end = zlib_codec.Z_FINISH if last else zlib_codec.Z_SYNC_FLUSH
    return compressor.compress(data) + compressor.flush(end)


def _member(name: str, value: np.ndarray) -> _Member:
    """The member ``name`` of ``value``: the bytes :func:`numpy.lib.format.write_array` writes.

    A C-ordered array's bytes are its own memory; any other is written out (Fortran order,
    strided views, object arrays refused as :func:`numpy.savez` refuses them).
    """
    array = np.asanyarray(value)
    if array.flags.c_contiguous and not array.dtype.hasobject:
        header = io.BytesIO()
        try:
            npy_format.write_array_header_1_0(header, npy_format.header_data_from_array_1_0(array))
        except ValueError:  # a header too long for version 1.0: write_array picks the version
            pass
        else:
            return _Member(name, header.getvalue(), memoryview(array.reshape(-1).view(np.uint8)))
    buffer = io.BytesIO()
    npy_format.write_array(buffer, array, allow_pickle=False)
    return _Member(name, b"", buffer.getbuffer())


def _chunks(member: _Member) -> list[tuple[bytes | memoryview, bool]]:
    """The member's bytes in pieces of :data:`CHUNK_BYTES` (at least one), with ``last`` flags.

    Only the first piece, which holds the header, is a copy.
    """
    first = CHUNK_BYTES - len(member.header)
    pieces: list[bytes | memoryview] = [member.header + member.data[:first]]
    pieces += [
        member.data[s : s + CHUNK_BYTES] for s in range(first, len(member.data), CHUNK_BYTES)
    ]
    return [(piece, k == len(pieces) - 1) for k, piece in enumerate(pieces)]


def _crc_and_choice(member: _Member) -> tuple[int, bool]:
    """CRC-32 of the member's bytes, and whether to deflate it (:func:`compresses`)."""
    return zlib_codec.crc32(member.data, zlib_codec.crc32(member.header)), compresses(member.data)


def _write_plain_zip(
    path: str | Path, members: list[_Member], pool: ThreadPoolExecutor | None
) -> None:
    """Write the archive with plain ZIP headers; deflate (and CRC) in ``pool`` if given."""

    def later(function: Callable[..., T], *args: object) -> Future[T]:
        """``function(*args)`` in the pool, or now (its result ready) without one."""
        if pool is not None:
            return pool.submit(function, *args)
        done: Future[T] = Future()
        done.set_result(function(*args))
        return done

    probes = [later(_crc_and_choice, member) for member in members]
    plans = []  # (member, its CRC, deflated-chunk futures or None: stored)
    for member, probe in zip(members, probes, strict=True):
        crc, deflate = probe.result()
        deflated = None
        if deflate:
            deflated = [later(deflate_chunk, piece, last) for piece, last in _chunks(member)]
        plans.append((member, crc, deflated))
    central = []
    with open(path, "wb") as out:
        for member, crc, deflated in plans:
            if deflated is None:
                method, body = zipfile.ZIP_STORED, (member.header, member.data)
            else:
                method, body = zipfile.ZIP_DEFLATED, tuple(f.result() for f in deflated)
            encoded, flags = _encoded_name(member.name)
            stored = sum(len(piece) for piece in body)
            fields = (_VERSION, flags, method, 0, _DOS_DATE, crc, stored, member.size)
            central.append((encoded, fields, out.tell()))
            out.write(_LOCAL.pack(0x04034B50, *fields, len(encoded), 0))
            out.write(encoded)
            for piece in body:
                out.write(piece)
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


def _write_with_zipfile(path: str | Path, members: list[_Member]) -> None:
    """The same archive through :mod:`zipfile` (one stream per member, ZIP64 where needed)."""
    with zipfile.ZipFile(path, "w", compresslevel=LEVEL, allowZip64=True) as archive:
        for member in members:
            # a member opened by name is dated 1980-01-01, as in the plain archive
            deflated = compresses(member.data)
            archive.compression = zipfile.ZIP_DEFLATED if deflated else zipfile.ZIP_STORED
            with archive.open(member.name, "w", force_zip64=member.size > _PLAIN_ZIP_LIMIT) as out:
                out.write(member.header)
                out.write(member.data)
