"""Property-based bad-input tests (issue 6): random and malformed scenario files, URDF
fragments and cell files. Every outcome is a valid object or one of the package's own
exceptions, never a raw error from numpy, Pinocchio, the XML or the TOML parser.

No simulation runs here: "valid" means a validated Scenario, PlanarArm or CellDescription.
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from qbss_pin.errors import QbssPinError
from qbss_pin.model.cell_description import CellDescription, cell_description_from_text
from qbss_pin.model.planar_arm import PlanarArm
from qbss_pin.model.urdf_writer import planar_arm_urdf
from qbss_pin.studies.scenario import _RULES, _SECTIONS, Scenario, scenario_from_text

# derandomize: CI sees the same 300 examples every run (a failure is reproducible)
SETTINGS = settings(
    max_examples=300,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)

# ---------------------------------------------------------------- TOML values
_scalars = st.one_of(
    st.booleans(),
    st.integers(min_value=-(10**6), max_value=10**6),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
)
_values = st.one_of(
    _scalars, st.lists(_scalars, max_size=7), st.lists(st.lists(_scalars, max_size=3), max_size=3)
)


def toml_value(value: object) -> str:
    """TOML text of a value (floats: inf/nan spelled the TOML way)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if value != value:
            return "nan"
        if value in (float("inf"), float("-inf")):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    return "[" + ", ".join(toml_value(v) for v in value) + "]"  # type: ignore[attr-defined]


_scenario_keys = st.one_of(
    st.sampled_from([*_RULES, "name", "description", "cell"]),
    st.sampled_from(["gains.kv", "simulation.horizn", "foo", "plant.noise.sigma", "cell.name"]),
    st.from_regex(r"[a-z]{1,8}(\.[a-z_]{1,8}){0,2}", fullmatch=True),
)


@st.composite
def scenario_texts(draw) -> str:
    """TOML documents: valid-looking keys with random values, unknown keys, or garbage."""
    kind = draw(st.integers(0, 9))
    if kind == 0:
        return draw(st.text(max_size=200))
    entries = draw(st.dictionaries(_scenario_keys, _values, max_size=8))
    sections: dict[str, list[str]] = {}
    for key, value in entries.items():
        section, _, name = key.rpartition(".")
        sections.setdefault(section, []).append(f"{name} = {toml_value(value)}")
    lines = list(sections.pop("", []))
    for section, body in sections.items():
        lines += [f"[{section}]", *body]
    text = "\n".join(lines)
    if kind == 1 and text:  # truncated
        text = text[: draw(st.integers(0, len(text)))]
    return text


@SETTINGS
@given(scenario_texts())
def test_random_scenario_text_is_a_scenario_or_a_package_error(text):
    try:
        result = scenario_from_text(text, "random.toml")
    except QbssPinError as exc:
        assert "random.toml" in str(exc) or "--set" in str(exc)
        return
    assert isinstance(result, Scenario)


@SETTINGS
@given(st.sampled_from(sorted(_RULES)), _values)
def test_single_key_with_random_value(key, value):
    section, _, name = key.rpartition(".")
    text = f"[{section}]\n{name} = {toml_value(value)}\n"
    try:
        result = scenario_from_text(text, "one.toml")
    except QbssPinError as exc:
        message = str(exc)
        assert "one.toml" in message
        assert (
            key in message
            or "simulation." in message  # a consistency rule names the related key
            or "approximator." in message
            or "not valid TOML" in message  # a control character the TOML writer kept raw
        )
        return
    assert isinstance(result, Scenario)
    assert section in _SECTIONS


# ---------------------------------------------------------------- URDF fragments
_numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=32),
    st.integers(-5, 5),
    st.sampled_from(["abc", "", "1e400", "-0", "1 2"]),
)


@st.composite
def urdf_texts(draw) -> str:
    """URDF skeletons with random joint types, axes, masses and inertias; or damaged text."""
    n = draw(st.sampled_from([0, 1, 2, 3, 3, 3, 3, 4]))
    lengths = [draw(st.floats(0.1, 2.0)) for _ in range(max(n, 1))]
    text = planar_arm_urdf("fuzz", lengths, [1.0] * len(lengths))
    if n == 0:
        text = text.replace('type="revolute"', 'type="fixed"')

    def sometimes() -> bool:
        return draw(st.integers(0, 3)) == 0

    for k in range(1, len(lengths) + 1):
        if sometimes():
            kind = draw(
                st.sampled_from(
                    ["revolute", "continuous", "prismatic", "fixed", "floating", "planar", "bogus"]
                )
            )
            text = text.replace(
                f'<joint name="joint{k}" type="revolute">', f'<joint name="joint{k}" type="{kind}">'
            )
        if sometimes():
            axis = " ".join(str(draw(_numbers)) for _ in range(3))
            marker = f'<joint name="joint{k}"'
            head, _, tail = text.partition(marker)
            text = head + marker + tail.replace('<axis xyz="0 0 1"/>', f'<axis xyz="{axis}"/>', 1)
        if sometimes():
            marker = f'<link name="link{k}">'
            head, _, tail = text.partition(marker)
            tail = tail.replace('<mass value="1"/>', f'<mass value="{draw(_numbers)}"/>', 1)
            for field in ("ixx", "iyy", "izz", "ixy"):
                if draw(st.booleans()):
                    start = tail.index(f'{field}="') + len(field) + 2
                    end = tail.index('"', start)
                    tail = tail[:start] + str(draw(_numbers)) + tail[end:]
            text = head + marker + tail
    damage = draw(st.integers(0, 7))
    if damage == 1:
        text = text[: draw(st.integers(0, len(text)))]
    elif damage == 2:
        text = draw(st.text(max_size=300))
    elif damage == 3:
        at = draw(st.integers(0, len(text)))
        text = (
            text[:at]
            + draw(st.sampled_from(["<", ">", "&", '"', "\x00", "<link/>", "]]>"]))
            + text[at:]
        )
    return text


@SETTINGS
@given(urdf_texts(), st.sampled_from(["end_effector", "link3", "tool0"]))
def test_random_urdf_is_an_arm_or_a_model_error(text, ee_frame):
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "fuzz.urdf"
        path.write_bytes(text.encode("utf-8", "surrogatepass"))
        try:
            arm = PlanarArm(path, ee_frame=ee_frame)
        except QbssPinError as exc:
            assert "fuzz.urdf" in str(exc) or "elbow" in str(exc)
            return
        assert isinstance(arm, PlanarArm)
        assert all(arm.model.inertias[k].mass > 0 for k in (1, 2, 3))


# ---------------------------------------------------------------- cell files
_cell_keys = st.one_of(
    st.sampled_from(
        [
            "name",
            "description",
            "package_dirs",
            "gravity",
            "arm1.urdf",
            "arm1.base",
            "arm1.ee_frame",
            "arm1.elbow",
            "arm2.urdf",
            "arm2.base",
            "arm2.elbow",
            "object.mass",
            "object.size",
            "object.inertia",
            "grasp.offsets",
            "grasp.angles",
            "motors.gear_ratio",
            "motors.resistance",
            "arm3.urdf",
            "object.colour",
            "camera",
        ]
    ),
    st.from_regex(r"[a-z]{1,6}(\.[a-z_]{1,6})?", fullmatch=True),
)

VALID_CELL = {
    "arm1.urdf": "arm_light.urdf",
    "arm1.base": [-0.55, 0.7, 0.0],
    "arm1.elbow": -1,
    "arm2.urdf": "arm_light",
    "arm2.base": [0.55, 0.7, 0.0],
    "object.mass": 0.5,
    "object.size": [0.4, 0.08, 0.05],
    "grasp.offsets": [[-0.2, 0.0], [0.2, 0.0]],
    "grasp.angles": [0.0, 3.14159],
}


@st.composite
def cell_texts(draw) -> str:
    """A valid cell with random keys changed, added or removed; or garbage text."""
    if draw(st.integers(0, 9)) == 0:
        return draw(st.text(max_size=200))
    entries = dict(VALID_CELL)
    for key in draw(st.lists(st.sampled_from(sorted(VALID_CELL)), max_size=2)):
        entries.pop(key, None)
    entries.update(draw(st.dictionaries(_cell_keys, _values, max_size=3)))
    sections: dict[str, list[str]] = {}
    for key, value in entries.items():
        section, _, name = key.rpartition(".")
        sections.setdefault(section, []).append(f"{name} = {toml_value(value)}")
    lines = list(sections.pop("", []))
    for section, body in sections.items():
        lines += [f"[{section}]", *body]
    return "\n".join(lines)


@SETTINGS
@given(cell_texts())
def test_random_cell_text_is_a_cell_or_a_package_error(text):
    try:
        description = cell_description_from_text(text, "fuzz-cell.toml")
        cell = description.build(motors=False)
    except QbssPinError as exc:
        assert "fuzz-cell.toml" in str(exc)
        return
    assert isinstance(description, CellDescription)
    assert len(cell.arms) == 2
