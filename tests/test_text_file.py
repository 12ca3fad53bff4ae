"""Scenario, cell and sweep files that cannot be read: one error naming the file and why.

(A folder in place of a file is refused earlier, as not found, by each kind's path lookup.)
"""

from __future__ import annotations

import pytest

from qbss_pin.errors import CellDescriptionError
from qbss_pin.model.cell_description import load_cell_description
from qbss_pin.studies.scenario import ScenarioError, load_scenario
from qbss_pin.sweeps.spec import SweepError, load_sweep

LOADERS = [
    (load_scenario, ScenarioError, "scenario"),
    (load_cell_description, CellDescriptionError, "cell"),
    (load_sweep, SweepError, "sweep"),
]


@pytest.mark.parametrize(("load", "error", "kind"), LOADERS, ids=[k for *_, k in LOADERS])
def test_a_file_that_is_not_utf8_is_refused_by_name(tmp_path, load, error, kind):
    path = tmp_path / "latin1.toml"
    path.write_bytes('name = "caf\xe9"\n'.encode("latin-1"))
    with pytest.raises(error) as info:
        load(path)
    message = str(info.value)
    assert f"cannot read {kind} file {path}" in message and "utf-8" in message
