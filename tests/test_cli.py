"""The command line: the demo writes its files, bad input exits with status 2."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from qbss_pin.cli.commands import PAPER_INITIAL_POSE, main


def test_demo_writes_dynamics_and_basis_plot(tmp_path: Path, capsys) -> None:
    assert main(["demo", "--out", str(tmp_path)]) == 0
    report = json.loads((tmp_path / "cell_dynamics.json").read_text())
    assert report["closure_residual"] < 1e-10
    M_c = np.array(report["M_c"])
    assert np.allclose(M_c, M_c.T) and np.all(np.linalg.eigvalsh(M_c) > 0)
    assert np.allclose(report["object_pose_m_m_rad"], PAPER_INITIAL_POSE)
    png = (tmp_path / "qbss_basis.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    assert "M_c" in capsys.readouterr().out
    assert not list(tmp_path.glob(".*")), "temporary files left behind"


def test_unreachable_pose_exits_2_with_message(capsys) -> None:
    assert main(["cell", "--pose", "0", "5", "0"]) == 2
    err = capsys.readouterr().err
    assert "arm 1" in err and "unreachable" in err


def test_basis_plot_rejects_bad_q(tmp_path: Path, capsys) -> None:
    assert main(["basis", "-o", str(tmp_path / "b.png"), "--q", "1.5"]) == 2
    assert "q" in capsys.readouterr().err
    assert not (tmp_path / "b.png").exists()
