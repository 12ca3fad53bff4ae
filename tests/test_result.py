"""SimulationResult persistence: round trip, atomicity, errors on bad files, metadata."""

from __future__ import annotations

import dataclasses
import errno
import io
import json
import platform
import zipfile
from pathlib import Path

import numpy as np
import pinocchio
import pytest
import scipy

import qbss_pin
from qbss_pin.control.pd_controller import TaskSpacePID
from qbss_pin.control.trajectories import Lemniscate
from qbss_pin.model.cooperative_cell import CooperativeCell
from qbss_pin.plant.cooperative_plant import CooperativePlant
from qbss_pin.plant.disturbance import PaperDisturbance
from qbss_pin.simulation import npz_writer
from qbss_pin.simulation.engine import simulate
from qbss_pin.simulation.npz_writer import write_npz
from qbss_pin.simulation.options import SimulationOptions
from qbss_pin.simulation.result import ARRAY_FIELDS, ResultFileError, SimulationResult

ARRAYS = ("t", *ARRAY_FIELDS, "controller_states")


def synthetic(n: int, seed: int, **metadata) -> SimulationResult:
    """A result with random arrays, two signals and nested metadata."""
    rng = np.random.default_rng(seed)
    arrays = {name: rng.normal(size=(n, *shape)) for name, shape in ARRAY_FIELDS.items()}
    if n:
        arrays["x_d"][0] = np.nan  # NaN must survive
    return SimulationResult(
        t=np.linspace(0.0, 1.0, n),
        **arrays,
        controller_states=rng.normal(size=(n, 4)),
        signals={"sigma_hat": rng.normal(size=(n, 3)), "weights": rng.normal(size=(n, 33))},
        metadata={
            "status": "completed",
            "seed": seed,
            "nested": {"gains": [1.0, 2.5], "name": "ünïcode", "flag": True, "none": None},
            **metadata,
        },
    )


def assert_same(a: SimulationResult, b: SimulationResult) -> None:
    for name in ARRAYS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape, name
        assert x.dtype == y.dtype, name
        np.testing.assert_array_equal(x, y, err_msg=name)
    assert a.signals.keys() == b.signals.keys()
    for name in a.signals:
        np.testing.assert_array_equal(a.signals[name], b.signals[name], err_msg=name)
    assert a.metadata == b.metadata


def test_round_trip_keeps_every_array_signal_and_metadata(tmp_path: Path):
    original = synthetic(17, seed=1)
    path = original.save(tmp_path / "run")
    assert path == tmp_path / "run.npz"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.json", "run.npz"]
    for where in (path, tmp_path / "run", str(path)):
        assert_same(original, SimulationResult.load(where))


def test_round_trip_of_an_empty_result(tmp_path: Path):
    empty = synthetic(0, seed=2)
    loaded = SimulationResult.load(empty.save(tmp_path / "empty.npz"))
    assert len(loaded) == 0
    assert_same(empty, loaded)


@pytest.fixture(scope="module")
def short_run() -> tuple[SimulationResult, SimulationOptions]:
    cell = CooperativeCell.default()
    plant = CooperativePlant(cell, PaperDisturbance())
    traj = Lemniscate()
    y0 = plant.initial_state(traj.evaluate(0.0)[0] + np.array([0.05, -0.05, 0.0]))
    options = SimulationOptions(t_final=0.1)
    run = simulate(plant, TaskSpacePID(cell, traj), y0, options, metadata={"scenario": "test"})
    return run, options


def test_metadata_records_versions_and_options(short_run, tmp_path: Path):
    run, options = short_run
    meta = run.metadata
    assert meta["status"] == "completed" and run.completed
    assert meta["controller"] == "pid" and meta["mode"] == "continuous"
    assert meta["scenario"] == "test"
    versions = meta["versions"]
    assert versions["qbss_pin"] == qbss_pin.__version__
    assert versions["numpy"] == np.__version__
    assert versions["scipy"] == scipy.__version__
    assert versions["pinocchio"] == pinocchio.__version__
    assert versions["python"] == platform.python_version()
    assert meta["options"] == dataclasses.asdict(options)
    assert meta["options"]["t_final"] == 0.1
    loaded = SimulationResult.load(run.save(tmp_path / "short"))
    assert_same(run, loaded)
    on_disk = json.loads((tmp_path / "short.json").read_text())
    assert on_disk["versions"] == versions
    assert on_disk["options"]["method"] == "BDF"


def test_failing_save_leaves_the_earlier_result_intact(tmp_path: Path, monkeypatch):
    earlier = synthetic(5, seed=3)
    earlier.save(tmp_path / "run")
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}

    class FillingDisk(io.FileIO):
        """A file on a disk that fills after its first kilobyte."""

        def write(self, data) -> int:
            if self.tell() + len(data) > 1024:
                raise OSError(errno.ENOSPC, "No space left on device")
            return super().write(data)

    monkeypatch.setattr(npz_writer, "open", FillingDisk, raising=False)
    with pytest.raises(OSError, match="No space left"):
        synthetic(9, seed=4).save(tmp_path / "run")
    after = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    assert after == before  # same files (no temporary debris), same bytes
    monkeypatch.undo()
    assert_same(earlier, SimulationResult.load(tmp_path / "run"))


def test_unserialisable_metadata_does_not_replace_the_earlier_arrays(tmp_path: Path):
    """A save that fails on its metadata must not leave new arrays beside old metadata."""
    earlier = synthetic(5, seed=5)
    earlier.save(tmp_path / "run")
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    with pytest.raises((TypeError, ValueError, qbss_pin.QbssPinError)):
        synthetic(9, seed=6, handle=object()).save(tmp_path / "run")
    after = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    assert after.keys() == before.keys()
    assert after["run.npz"] == before["run.npz"], (
        "run.npz was replaced by the failed save while run.json kept the earlier metadata: "
        f"load now returns {len(SimulationResult.load(tmp_path / 'run'))} samples (the failed "
        f"save's) with the earlier result's metadata"
    )
    assert_same(earlier, SimulationResult.load(tmp_path / "run"))


def test_unserialisable_metadata_leaves_no_orphan_file(tmp_path: Path):
    with pytest.raises((TypeError, ValueError, qbss_pin.QbssPinError)):
        synthetic(3, seed=7, handle=object()).save(tmp_path / "new")
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_load_of_a_missing_file_names_it(tmp_path: Path):
    with pytest.raises(ResultFileError, match=r"nothing\.npz"):
        SimulationResult.load(tmp_path / "nothing")
    synthetic(3, seed=8).save(tmp_path / "half")
    (tmp_path / "half.json").unlink()
    with pytest.raises(ResultFileError, match=r"half\.json"):
        SimulationResult.load(tmp_path / "half.npz")


def test_load_of_a_foreign_npz_names_it(tmp_path: Path):
    np.savez(tmp_path / "foreign.npz", a=np.arange(3), b=np.eye(2))
    (tmp_path / "foreign.json").write_text("{}")
    with pytest.raises(ResultFileError, match=r"foreign\.npz.*not a qbss_pin result") as info:
        SimulationResult.load(tmp_path / "foreign.npz")
    assert "x_o" in str(info.value)  # it says what is missing
    np.savez(tmp_path / "alone.npz", a=np.arange(3))
    with pytest.raises(ResultFileError, match="alone"):
        SimulationResult.load(tmp_path / "alone.npz")


def test_load_of_an_existing_file_that_is_not_a_result_says_so(tmp_path: Path):
    notes = tmp_path / "notes.txt"
    notes.write_text("not a result")
    with pytest.raises(ResultFileError, match=r"notes\.txt is not a qbss_pin result") as info:
        qbss_pin.load_result(notes)
    assert "not found" not in str(info.value) and "notes.npz" not in str(info.value)
    assert not isinstance(info.value, FileNotFoundError)
    (tmp_path / "notes.npz").write_bytes(b"plain text, not a zip")  # an npz that is not one
    (tmp_path / "notes.json").write_text("{}")
    with pytest.raises(ResultFileError, match=r"notes\.txt is not a qbss_pin result"):
        qbss_pin.load_result(notes)  # the existing path is read, no .npz put in its place
    with pytest.raises(ResultFileError, match=r"notes\.npz is not a qbss_pin result: not an npz"):
        qbss_pin.load_result(tmp_path / "notes.npz")


def test_load_of_a_missing_file_is_a_file_not_found_error(tmp_path: Path):
    from qbss_pin.simulation.result import ResultNotFoundError

    with pytest.raises(ResultNotFoundError, match=r"not found: .*gone\.npz$") as info:
        qbss_pin.load_result(tmp_path / "gone.npz")
    assert isinstance(info.value, FileNotFoundError)
    with pytest.raises(FileNotFoundError, match=r"not found: .*gone \(nor .*gone\.npz\)"):
        qbss_pin.load_result(tmp_path / "gone")


def test_load_of_a_folder_or_the_json_half(tmp_path: Path):
    run = synthetic(4, seed=11)
    run.save(tmp_path / "observer" / "result.npz")
    with pytest.raises(ResultFileError, match=r"is a folder.*observer/result\.npz"):
        qbss_pin.load_result(tmp_path)
    again = qbss_pin.load_result(tmp_path / "observer" / "result.json")
    assert np.array_equal(again.x_o, run.x_o)
    assert np.array_equal(qbss_pin.load_result(tmp_path / "observer" / "result").x_o, run.x_o)


def test_load_of_a_wrong_type_names_the_parameter():
    with pytest.raises(TypeError, match=r"path must be a str or (pathlib\.Path|a path).*got int 3"):
        qbss_pin.load_result(3)


@pytest.mark.parametrize(
    "damage",
    ["garbage", "truncated_npz", "bad_json"],
)
def test_load_of_a_damaged_result_raises_result_file_error(tmp_path: Path, damage: str):
    path = synthetic(20, seed=9).save(tmp_path / "run")
    if damage == "garbage":
        path.write_bytes(b"not a zip archive" * 10)
    elif damage == "truncated_npz":  # what an interrupted copy leaves
        raw = path.read_bytes()
        path.write_bytes(raw[: len(raw) // 2])
    else:
        path.with_suffix(".json").write_text("{not json")
    with pytest.raises(ResultFileError, match=r"run\.npz"):
        SimulationResult.load(path)


def test_an_npz_member_is_compressed_only_when_it_compresses(tmp_path: Path):
    rng = np.random.default_rng(7)
    arrays = {
        "noise": rng.normal(size=(4001, 6)),  # measured series: incompressible
        "weights": np.repeat(rng.normal(size=(1, 99)), 4001, axis=0),  # repetitive
        "with_nan": np.where(rng.random((50, 3)) < 0.2, np.nan, 1.0),
        "empty": np.empty((0, 6)),
        "flags": rng.random(300) < 0.5,
        "index": np.arange(-5, 5, dtype=np.int32),
    }
    write_npz(tmp_path / "r.npz", arrays)
    with np.load(tmp_path / "r.npz") as loaded, np.load(_reference(tmp_path, arrays)) as ref:
        assert loaded.files == ref.files == list(arrays)
        for name, value in arrays.items():  # numpy reads what savez_compressed writes
            assert loaded[name].dtype == ref[name].dtype == value.dtype
            np.testing.assert_array_equal(loaded[name], value)
            np.testing.assert_array_equal(ref[name], value)
    methods = {i.filename: i.compress_type for i in zipfile.ZipFile(tmp_path / "r.npz").infolist()}
    assert methods["noise.npy"] == zipfile.ZIP_STORED
    assert methods["weights.npy"] == zipfile.ZIP_DEFLATED
    sizes = {i.filename: i.compress_size for i in zipfile.ZipFile(tmp_path / "r.npz").infolist()}
    assert sizes["weights.npy"] < 0.1 * arrays["weights"].nbytes


def _reference(folder: Path, arrays: dict[str, np.ndarray]) -> Path:
    np.savez_compressed(folder / "reference.npz", **arrays)
    return folder / "reference.npz"
