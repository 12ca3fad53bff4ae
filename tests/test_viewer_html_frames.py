"""run.html's content is meshcat's: the faster quaternions and packer change only the time.

The animation's transforms are converted with an exact closed form for rigid placements and
packed with the msgpack C extension; meshcat's own animation converts every matrix by an
eigenvalue problem and its server packs with umsgpack. Checked against those references:
the quaternions, the packed bytes, and the decoded commands of a whole file.
"""

from __future__ import annotations

import dataclasses

import meshcat.animation as ma
import meshcat.transformations as tf
import numpy as np
import pytest
import umsgpack
from html_content import html_commands

import qbss_pin as qp
from qbss_pin.viewer import cell_viewer, scene
from qbss_pin.viewer import html as html_module

RNG = np.random.default_rng(7)


def _meshcat_quaternion(matrix):
    q = tf.quaternion_from_matrix(matrix)  # (w, x, y, z), w >= 0
    return np.array([q[1], q[2], q[3], q[0]])


def _rotations():
    for _ in range(300):
        yield tf.random_rotation_matrix(RNG.random(3))
    for angle in (0.0, np.pi, -np.pi / 2, 1e-9, np.pi - 1e-9):  # every branch of the form
        for axis in ((1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 1, 0), (1, -2, 3)):
            yield tf.rotation_matrix(angle, axis)


def test_rigid_placements_take_the_quaternion_meshcat_computes():
    for matrix in _rotations():
        matrix[:3, 3] = RNG.normal(size=3)
        ours = np.array(html_module._quaternion(matrix))
        theirs = _meshcat_quaternion(matrix)
        if abs(theirs[3]) < 1e-12:  # w = 0: q and -q are the same rotation
            theirs = theirs * np.sign(theirs @ ours)
        np.testing.assert_allclose(ours, theirs, atol=1e-12)


def test_a_scaled_placement_takes_meshcats_nearest_quaternion():
    matrix = tf.rotation_matrix(0.8, (0.3, 0.4, 0.5))
    matrix[:3, :3] = matrix[:3, :3] @ np.diag([2.0, 1.0, 0.5])  # a mesh with a scale
    np.testing.assert_array_equal(html_module._quaternion(matrix), _meshcat_quaternion(matrix))


@pytest.fixture(scope="module")
def runs():
    scenario = qp.load_scenario("paper")
    return {n: qp.simulate_scenario(scenario, n, horizon=0.5) for n in ("full", "observer")}


def test_the_packer_writes_umsgpacks_bytes(runs, monkeypatch):
    commands = []
    send = html_module._RecordingWindow.send

    def spy(self, command):
        commands.append(command.lower())
        return send(self, command)

    monkeypatch.setattr(html_module._RecordingWindow, "send", spy)
    html_module.build_animation_html(runs, forces="internal")
    assert len(commands) > 20
    for data in commands:
        assert html_module._pack(data) == umsgpack.packb(data, force_float_precision="single")


def _stepwise(anim, vis, viewer, times, forces):
    """The reference: Pinocchio's ``display`` frame by frame into meshcat's stock frames."""
    for k, t in enumerate(times):
        frame = ma.AnimationFrameVisualizer(anim, vis.path, k)
        viewer.vis = frame
        for run in viewer.runs.values():
            for viz in (*run.arms, run.obj):
                viz.viewer = frame
            x_o, q, F, F_I = scene._sample(run.result, float(t))
            viewer.display(run.name, x_o, q)
            if forces is not None:
                arrows = viewer._arrow_transforms(x_o, F if forces == "grasp" else F_I)
                for i, (T, length) in enumerate(arrows):
                    arrow = frame[f"qbss_pin/{run.node}/forces/arm{i + 1}"]
                    arrow.set_transform(T)
                    arrow.set_property("scale", "vector3", [1.0, length, 1.0])
    viewer.vis = vis
    for run in viewer.runs.values():
        for viz in (*run.arms, run.obj):
            viz.viewer = vis


def _diverged(result, at: float):
    """``result`` with every pose and joint angle not finite from ``at`` [s] on."""
    x_o, q = result.x_o.copy(), result.q.copy()
    x_o[result.t >= at] = np.nan
    q[result.t >= at] = np.nan
    return dataclasses.replace(result, x_o=x_o, q=q)


def _scaled_models(arm):
    """The arm's display models, its last (moving) body mirrored by its mesh scale.

    A positive scale leaves the quaternion meshcat takes unchanged; a mirror does not.
    """
    model, geometry = scene._arm_models(arm)
    geometry.geometryObjects[-1].meshScale = np.array([2.0, -1.0, 0.5])  # mirrored in y
    return model, geometry


@pytest.mark.parametrize(("forces", "scaled"), [("grasp", False), (None, True)])
def test_the_file_holds_what_meshcats_own_animation_frames_give(runs, monkeypatch, forces, scaled):
    runs = {**runs, "diverged": _diverged(runs["observer"], 0.3)}  # keys stop at 0.3 s
    if scaled:
        monkeypatch.setattr(cell_viewer, "_arm_models", _scaled_models)
    ours = html_commands(html_module.build_animation_html(runs, forces=forces))
    monkeypatch.setattr(html_module, "_record_runs", _stepwise)
    monkeypatch.setattr(
        html_module,
        "_animation_frame_class",
        lambda: lambda animation, path, frame: ma.AnimationFrameVisualizer(animation, path, frame),
    )
    stock = html_commands(html_module.build_animation_html(runs, forces=forces))
    assert ours[:-1] == stock[:-1]  # the scene: objects, properties, transforms
    animation, reference = ours[-1]["animations"], stock[-1]["animations"]
    assert [a["path"] for a in animation] == [a["path"] for a in reference]
    shorter = 0
    for a, b in zip(animation, reference, strict=True):
        for track, expected in zip(a["clip"]["tracks"], b["clip"]["tracks"], strict=True):
            assert track["name"] == expected["name"]
            assert [key["time"] for key in track["keys"]] == [
                key["time"] for key in expected["keys"]
            ]
            values = np.array([key["value"] for key in track["keys"]], dtype=float)
            wanted = np.array([key["value"] for key in expected["keys"]], dtype=float)
            np.testing.assert_allclose(values, wanted, atol=1e-6)  # single precision
            shorter += len(track["keys"]) < len(animation[0]["clip"]["tracks"][0]["keys"])
    assert shorter > 0  # the diverged run's bodies have fewer keys
