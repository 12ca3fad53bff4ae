"""``write_npz``: members deflated in chunks on several cores, in a plain ZIP archive.

Checked against what does not share its code: :mod:`zipfile`'s own reader and CRC check
(``testzip``), :func:`numpy.load`, zlib's one-stream decompressor, and the same arrays
written by :func:`numpy.savez_compressed`.
"""

from __future__ import annotations

import io
import itertools
import zipfile
import zlib
from pathlib import Path

import numpy as np
import pytest

from qbss_pin.simulation import npz_writer
from qbss_pin.simulation.npz_writer import deflate_chunk, write_npz


def _arrays() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(11)
    return {
        "t": np.linspace(0.0, 20.0, 4001),
        # adapted weights: steps of a slow drift, held between updates (they compress)
        "weights": np.repeat(np.cumsum(rng.normal(size=(81, 99)), axis=0), 50, axis=0)[:4001],
        "noise": rng.normal(size=(4001, 6)),
        "empty": np.empty((0, 6)),
        "flags": rng.random(300) < 0.5,
        "index": np.arange(-5, 5, dtype=np.int32),
        "signal__σ": rng.normal(size=(10, 2)),  # a name that is not ASCII
        # not C-ordered, hence written out rather than read in place
        "fortran": np.asfortranarray(rng.normal(size=(300, 7))),
        "strided": np.arange(3000.0)[::3],
        "record": np.array([(1, 2.5), (3, -1.0)], dtype=[("k", "<i4"), ("v", "<f8")]),
    }


def _check(path: Path, arrays: dict[str, np.ndarray]) -> dict[str, zipfile.ZipInfo]:
    """The archive is whole (every CRC), lists the arrays in order and holds their values."""
    with zipfile.ZipFile(path) as archive:
        assert archive.testzip() is None
        infos = {info.filename: info for info in archive.infolist()}
    with np.load(path) as loaded:
        assert loaded.files == list(arrays)
        for name, value in arrays.items():
            assert loaded[name].dtype == value.dtype
            np.testing.assert_array_equal(loaded[name], value)
    return infos


@pytest.mark.parametrize("chunk", [1000, 64 * 1024, npz_writer.CHUNK_BYTES])
def test_members_deflated_in_chunks_read_back_whole(tmp_path, monkeypatch, chunk):
    monkeypatch.setattr(npz_writer, "CHUNK_BYTES", chunk)
    arrays = _arrays()
    write_npz(tmp_path / "r.npz", arrays)
    infos = _check(tmp_path / "r.npz", arrays)
    assert infos["weights.npy"].compress_type == zipfile.ZIP_DEFLATED
    assert infos["weights.npy"].file_size > 5 * chunk  # cut into several chunks
    assert infos["noise.npy"].compress_type == zipfile.ZIP_STORED


def _sizes(path: Path) -> dict[str, int]:
    with zipfile.ZipFile(path) as archive:
        return {info.filename: info.compress_size for info in archive.infolist()}


def test_the_archive_holds_what_savez_compressed_writes(tmp_path):
    arrays = _arrays()
    write_npz(tmp_path / "r.npz", arrays)
    np.savez_compressed(tmp_path / "reference.npz", **arrays)
    with zipfile.ZipFile(tmp_path / "r.npz") as ours:
        with zipfile.ZipFile(tmp_path / "reference.npz") as reference:
            assert ours.namelist() == reference.namelist()
            for name in reference.namelist():  # the same .npy bytes, member by member
                assert ours.read(name) == reference.read(name)
    # in chunks: the same level in one stream, but for the row (792 bytes) that starts each
    # chunk, which has no earlier row to refer to
    with zipfile.ZipFile(tmp_path / "reference.npz") as reference:
        npy = reference.read("weights.npy")
    one_stream = len(npz_writer.zlib_codec.compress(npy, npz_writer.LEVEL))
    restarts = len(npy) // npz_writer.CHUNK_BYTES
    assert _sizes(tmp_path / "r.npz")["weights.npy"] < one_stream + restarts * 1024


@pytest.mark.parametrize("how", ["one core", "zipfile with ZIP64"])
def test_one_core_and_the_zipfile_fallback_write_the_same_archive_contents(
    tmp_path, monkeypatch, how
):
    arrays = _arrays()
    write_npz(tmp_path / "parallel.npz", arrays)
    if how == "one core":
        monkeypatch.setattr(npz_writer, "usable_cores", lambda: 1)
    else:
        monkeypatch.setattr(npz_writer, "_PLAIN_ZIP_LIMIT", 1)  # as if past 4 GiB
    write_npz(tmp_path / "other.npz", arrays)
    _check(tmp_path / "other.npz", arrays)
    with (
        zipfile.ZipFile(tmp_path / "parallel.npz") as a,
        zipfile.ZipFile(tmp_path / "other.npz") as b,
    ):
        assert [(i.filename, i.compress_type) for i in a.infolist()] == [
            (i.filename, i.compress_type) for i in b.infolist()
        ]


@pytest.mark.filterwarnings("ignore:Stored array in format 2.0")
def test_a_member_holds_the_bytes_numpy_writes_for_its_array():
    arrays = _arrays()
    # a header too long for .npy version 1.0 (65535 bytes): numpy picks version 2.0
    arrays["wide"] = np.zeros(2, dtype=[(f"field_{k:05d}", "<f4") for k in range(7000)])
    for name, value in arrays.items():
        expected = io.BytesIO()
        np.lib.format.write_array(expected, value, allow_pickle=False)
        member = npz_writer._member(name, value)
        assert member.header + bytes(member.data) == expected.getvalue(), name
        assert member.size == len(expected.getvalue())


def test_without_zlib_ng_the_standard_zlib_writes_the_same_contents(tmp_path, monkeypatch):
    arrays = _arrays()
    write_npz(tmp_path / "ng.npz", arrays)
    monkeypatch.setattr(npz_writer, "zlib_codec", zlib)
    write_npz(tmp_path / "zlib.npz", arrays)
    _check(tmp_path / "zlib.npz", arrays)
    with zipfile.ZipFile(tmp_path / "ng.npz") as a, zipfile.ZipFile(tmp_path / "zlib.npz") as b:
        for name in a.namelist():
            assert a.read(name) == b.read(name)


def test_chunks_deflated_apart_join_into_one_deflate_stream():
    rng = np.random.default_rng(3)
    data = np.cumsum(rng.integers(0, 3, size=300_000)).astype(np.int64).tobytes()
    cuts = [0, 1, 77_777, 1_000_000, len(data) - 5, len(data)]
    stream = b"".join(
        deflate_chunk(data[a:b], last=b == len(data)) for a, b in itertools.pairwise(cuts)
    )
    inflater = zlib.decompressobj(-zlib.MAX_WBITS)
    assert inflater.decompress(stream) == data
    assert inflater.eof and not inflater.unused_data  # the last chunk ended the stream


def test_the_saving_warm_up_leaves_no_thread_behind(tmp_path):
    """A process with threads may not fork its workers (forking.fork_is_safe)."""
    import threading

    before = threading.active_count()
    npz_writer.warm_up()
    assert threading.active_count() == before
    arrays = _arrays()
    write_npz(tmp_path / "r.npz", arrays)
    _check(tmp_path / "r.npz", arrays)
    assert threading.active_count() == before
