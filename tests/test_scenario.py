"""Scenario files: the shipped ones, the paper's settings, TOML round trip, validation.

Every invalid input raises :class:`ScenarioError` before any simulation, and the message names
the file and the key (DESIGN section 4: every setting is a documented scenario field).
"""

from __future__ import annotations

import dataclasses
import math
import re
import sys
from pathlib import Path

import pytest

from qbss_pin.studies.scenario import (
    Scenario,
    ScenarioError,
    load_scenario,
    parse_override,
    scenario_from_text,
    scenario_path,
    scenario_to_toml,
    shipped_scenarios,
    shipped_scenarios_directory,
)

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

SHIPPED = ("paper", "paper-exact", "paper-printed-path", "paper-sampled-1khz")


def paper_text() -> str:
    return (shipped_scenarios_directory() / "paper.toml").read_text()


def write(tmp_path: Path, text: str, name: str = "mine.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def edit(text: str, old: str, new: str) -> str:
    """``text`` with the one line ``old`` replaced by ``new`` (fails if not exactly once)."""
    pattern = re.compile(rf"^{re.escape(old)}.*$", re.MULTILINE)
    assert len(pattern.findall(text)) == 1, old
    return pattern.sub(lambda _: new, text)


def assert_error(path: Path, *fragments: str) -> ScenarioError:
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    message = str(info.value)
    assert str(path) in message, message
    for fragment in fragments:
        assert fragment in message, (fragment, message)
    return info.value


# ---------------------------------------------------------------------- shipped scenarios
def test_the_four_scenarios_are_shipped() -> None:
    assert set(SHIPPED) <= set(shipped_scenarios())


@pytest.mark.parametrize("name", SHIPPED)
def test_every_shipped_scenario_loads(name: str) -> None:
    s = load_scenario(name)
    assert s.name == name
    assert s.description
    assert Path(s.source) == scenario_path(name)
    assert s.approximator.N + s.approximator.p + 1 == 11  # 11 terms per task axis


def test_paper_matches_design_section_4() -> None:
    s = load_scenario("paper")
    g = s.gains
    assert (g.l_v, g.gamma, g.k_v, g.mu, g.k_internal) == (45.0, 5.0, 15.0, 10.0, 100.0)
    assert g.F_Id == (0.0,) * 6
    lr = s.adaptation.learning_rate
    assert lr.full == 1e-5
    assert lr.observer == pytest.approx(1 / 3000, rel=1e-12)
    assert lr.full_filtered == pytest.approx(1 / 3000, rel=1e-12)
    assert lr.for_controller("full-filtered") == lr.full_filtered
    assert s.adaptation.kappa == 0.0 and s.adaptation.Q == 1.0 and s.adaptation.enabled
    a = s.approximator
    assert (a.name, a.N, a.p, a.alpha, a.beta, a.q) == ("qbss", 10, 0, 0.0, 0.0, 0.9)
    assert a.basis_input == "time"
    sim = s.simulation
    assert sim.horizon == 20.0 and sim.mode == "continuous" and sim.rate is None
    assert s.trajectory.name == "lemniscate"
    assert s.trajectory.initial_offset == (0.05, -0.05, 0.0)
    assert s.plant.disturbance_scale == 1.0 and s.plant.voltage_limit is None


def test_paper_exact_keeps_the_printed_learning_rate_everywhere() -> None:
    s = load_scenario("paper-exact")
    lr = s.adaptation.learning_rate
    assert (lr.full, lr.observer, lr.full_filtered) == (1e-5, 1e-5, 1e-5)
    # and otherwise is the paper scenario
    paper = load_scenario("paper")
    assert dataclasses.replace(
        s, name=paper.name, description=paper.description, source=paper.source,
        adaptation=paper.adaptation,
    ) == paper  # fmt: skip


def test_paper_printed_path_uses_the_printed_trajectory() -> None:
    assert load_scenario("paper-printed-path").trajectory.name == "paper-printed"


def test_paper_sampled_runs_at_1_khz() -> None:
    s = load_scenario("paper-sampled-1khz")
    assert s.simulation.mode == "sampled"
    assert s.simulation.rate == 1000.0
    assert s.simulation.delay_samples == 1
    assert s.gains.internal_force_law == "digital"
    # the proportional fallback is inside (18)'s one-sample bound with one sample of delay
    assert s.gains.k_internal < 0.217
    for name in ("ur5-pair-500hz", "panda-pair-1khz"):
        robot = load_scenario(name)
        assert robot.simulation.mode == "sampled" and robot.simulation.delay_samples == 1
        assert robot.gains.internal_force_law == "digital"
    assert load_scenario("ur5-pair-500hz").simulation.rate == 500.0


# ---------------------------------------------------------------------- round trip
def _variants() -> list[Scenario]:
    out = [load_scenario(n) for n in SHIPPED]
    base = out[0]
    out.append(
        dataclasses.replace(
            base,
            name="variant",
            description="saturated, noisy, phase basis",
            plant=dataclasses.replace(
                base.plant,
                voltage_limit=40.0,
                noise=dataclasses.replace(base.plant.noise, joint_angle_std=1e-5, seed=42),
            ),
            approximator=dataclasses.replace(
                base.approximator, basis_input="phase", alpha=0.5, beta=1.25, q=1.0
            ),
            adaptation=dataclasses.replace(base.adaptation, kappa=0.01, enabled=False),
        )
    )
    return out


@pytest.mark.parametrize("s", _variants(), ids=lambda s: s.name)
def test_toml_round_trip(s: Scenario, tmp_path: Path) -> None:
    text = scenario_to_toml(s)
    assert scenario_from_text(text, s.source) == s
    path = write(tmp_path, text)
    loaded = load_scenario(path)
    assert loaded.source == str(path)
    assert dataclasses.replace(loaded, source=s.source) == s


def test_toml_round_trip_of_a_description_with_quotes(tmp_path: Path) -> None:
    """A user's description may hold quotes and backslashes (valid in the user's file);
    the scenario.toml a study writes from it must stay valid TOML and load back the same."""
    text = edit(paper_text(), "description =", "description = 'the \"fast\" variant, C:\\tmp'")
    s = load_scenario(write(tmp_path, text))
    assert s.description == 'the "fast" variant, C:\\tmp'
    written = scenario_to_toml(s)
    try:
        tomllib.loads(written)
    except tomllib.TOMLDecodeError as exc:
        line = next(ln for ln in written.splitlines() if ln.startswith("description"))
        pytest.fail(f"scenario_to_toml wrote invalid TOML ({exc}): {line}")
    assert scenario_from_text(written, s.source) == s


# ---------------------------------------------------------------------- errors
def test_unknown_key_lists_the_valid_keys(tmp_path: Path) -> None:
    path = write(tmp_path, edit(paper_text(), "k_v =", "k_vv = 15.0"))
    err = assert_error(path, "k_vv", "[gains]", "valid keys")
    for key in ("l_v", "gamma", "k_v", "mu", "k_internal", "F_Id"):
        assert key in str(err)


def test_unknown_top_level_key(tmp_path: Path) -> None:
    path = write(tmp_path, "titel = 'x'\n" + paper_text())
    assert_error(path, "titel", "valid keys", "name", "description")


def test_unknown_section(tmp_path: Path) -> None:
    path = write(tmp_path, paper_text() + "\n[controller]\nname = 'x'\n")
    err = assert_error(path, "[controller]", "valid sections")
    assert "[gains]" in str(err)


def test_unknown_subsection(tmp_path: Path) -> None:
    path = write(tmp_path, paper_text() + "\n[gains.extra]\nx = 1.0\n")
    assert_error(path, "gains.extra")


def test_wrong_type_string_for_a_float(tmp_path: Path) -> None:
    path = write(tmp_path, edit(paper_text(), "mu =", 'mu = "ten"'))
    assert_error(path, "gains.mu", "number")


def test_wrong_type_float_for_an_integer(tmp_path: Path) -> None:
    path = write(tmp_path, edit(paper_text(), "N =", "N = 10.5"))
    assert_error(path, "approximator.N", "integer")


def test_wrong_type_bool_for_a_float(tmp_path: Path) -> None:
    path = write(tmp_path, edit(paper_text(), "gamma =", "gamma = true"))
    assert_error(path, "gains.gamma")


def test_wrong_vector_length(tmp_path: Path) -> None:
    path = write(tmp_path, edit(paper_text(), "initial_offset =", "initial_offset = [0.05, 0.0]"))
    assert_error(path, "trajectory.initial_offset", "3")


@pytest.mark.parametrize(
    ("old", "new", "key"),
    [
        ("k_v =", "k_v = -1.0", "gains.k_v"),
        ("gamma =", "gamma = 0.0", "gains.gamma"),
        ("k_internal =", "k_internal = -0.5", "gains.k_internal"),
        ("q =", "q = 1.5", "approximator.q"),
        ("q =", "q = 0.0", "approximator.q"),
        ("N =", "N = 0", "approximator.N"),
        ("horizon =", "horizon = 0.0", "simulation.horizon"),
        ("horizon =", "horizon = -20.0", "simulation.horizon"),
        ("rtol =", "rtol = 0.0", "simulation.rtol"),
        ("output_rate =", "output_rate = -200.0", "simulation.output_rate"),
        ("rate = 1000.0", "rate = 0.0", "plant.noise.rate"),
        ("full =", "full = 0.0", "adaptation.learning_rate.full"),
        ("observer =", "observer = -1e-3", "adaptation.learning_rate.observer"),
        ("kappa =", "kappa = -0.1", "adaptation.kappa"),
        ("Q =", "Q = 0.0", "adaptation.Q"),
        ("horizon =", "horizon = inf", "simulation.horizon"),
        ("mode =", 'mode = "discrete"', "simulation.mode"),
        ('name = "lemniscate"', 'name = "circle"', "trajectory.name"),
    ],
)
def test_out_of_range_values(tmp_path: Path, old: str, new: str, key: str) -> None:
    path = write(tmp_path, edit(paper_text(), old, new))
    assert_error(path, key)


def test_alpha_above_beta(tmp_path: Path) -> None:
    text = edit(edit(paper_text(), "alpha =", "alpha = 0.5"), "beta =", "beta = 0.25")
    assert_error(write(tmp_path, text), "approximator.alpha", "approximator.beta")
    ok = edit(edit(paper_text(), "alpha =", "alpha = 0.25"), "beta =", "beta = 0.5")
    assert load_scenario(write(tmp_path, ok, "ok.toml")).approximator.alpha == 0.25


def test_sampled_mode_needs_a_rate(tmp_path: Path) -> None:
    path = write(tmp_path, edit(paper_text(), "mode =", 'mode = "sampled"'))
    assert_error(path, "simulation.rate", "sampled")


def test_sampled_rate_must_be_positive(tmp_path: Path) -> None:
    text = (shipped_scenarios_directory() / "paper-sampled-1khz.toml").read_text()
    path = write(tmp_path, edit(text, "rate = 1000.0           # controller", "rate = -1000.0"))
    assert_error(path, "simulation.rate")


def test_malformed_toml(tmp_path: Path) -> None:
    path = write(tmp_path, paper_text().replace("[gains]", "[gains", 1))
    assert_error(path, "TOML")


def test_missing_file_and_unknown_name(tmp_path: Path) -> None:
    missing = tmp_path / "nope.toml"
    with pytest.raises(ScenarioError, match=r"nope\.toml"):
        load_scenario(missing)
    with pytest.raises(ScenarioError) as info:
        load_scenario("no-such-scenario")
    for name in SHIPPED:
        assert name in str(info.value)


def test_partial_file_takes_the_defaults(tmp_path: Path) -> None:
    s = load_scenario(write(tmp_path, 'name = "tiny"\n[gains]\nk_v = 20\n'))
    assert s.name == "tiny"
    assert s.gains.k_v == 20.0 and isinstance(s.gains.k_v, float)
    assert s.gains.mu == 10.0 and s.simulation.horizon == 20.0


# ---------------------------------------------------------------------- --set overrides
def test_parse_override_numbers_strings_lists() -> None:
    assert parse_override("gains.k_v=20") == ("gains.k_v", 20)
    assert parse_override("gains.k_v = 20.5") == ("gains.k_v", 20.5)
    assert parse_override("approximator.q=1e-1") == ("approximator.q", 0.1)
    assert parse_override("trajectory.name=paper-printed") == ("trajectory.name", "paper-printed")
    assert parse_override('trajectory.name="lemniscate"') == ("trajectory.name", "lemniscate")
    assert parse_override("trajectory.initial_offset=[0.1, -0.2, 0]") == (
        "trajectory.initial_offset",
        [0.1, -0.2, 0],
    )
    assert parse_override("adaptation.enabled=false") == ("adaptation.enabled", False)
    assert parse_override("adaptation.learning_rate.full-filtered=1e-4") == (
        "adaptation.learning_rate.full-filtered",
        1e-4,
    )


def test_parse_override_errors() -> None:
    with pytest.raises(ScenarioError, match="KEY=VALUE"):
        parse_override("gains.k_v")
    with pytest.raises(ScenarioError) as info:
        parse_override("bad.key=1")
    assert "bad.key" in str(info.value) and "gains.k_v" in str(info.value)


def test_overrides_apply() -> None:
    s = load_scenario(
        "paper",
        [
            "gains.k_v=20",
            "simulation.horizon=5",
            "trajectory.name=paper-printed",
            "trajectory.initial_offset=[0.01, 0.02, 0.0]",
            "adaptation.enabled=false",
            "adaptation.learning_rate.full-filtered=1e-4",
            "plant.voltage_limit=40",
            "name=quick",
        ],
    )
    assert s.gains.k_v == 20.0 and isinstance(s.gains.k_v, float)
    assert s.simulation.horizon == 5.0
    assert s.trajectory.name == "paper-printed"
    assert s.trajectory.initial_offset == (0.01, 0.02, 0.0)
    assert s.adaptation.enabled is False
    assert s.adaptation.learning_rate.full_filtered == 1e-4
    assert s.plant.voltage_limit == 40.0
    assert s.name == "quick"
    # the last override of a key wins
    assert load_scenario("paper", ["gains.mu=5", "gains.mu=6"]).gains.mu == 6.0


def test_sampled_mode_by_override() -> None:
    s = load_scenario("paper", ["simulation.mode=sampled", "simulation.rate=2000"])
    assert (s.simulation.mode, s.simulation.rate) == ("sampled", 2000.0)


@pytest.mark.parametrize(
    ("override", "fragments"),
    [
        ("gains.k_v=-1", ("gains.k_v", "out of range")),
        ("gains.k_v=fast", ("gains.k_v", "number")),
        ("approximator.q=1.5", ("approximator.q",)),
        ("approximator.N=10.0", ("approximator.N", "integer")),
        ("simulation.horizon=0", ("simulation.horizon",)),
        ("simulation.mode=sampled", ("simulation.rate",)),
        ("simulation.rate=500", ("simulation.rate", "continuous")),
        ("approximator.alpha=2", ("approximator.alpha", "approximator.beta")),
        ("trajectory.initial_offset=[1, 2]", ("trajectory.initial_offset",)),
        ("adaptation.enabled=1", ("adaptation.enabled",)),
        ("gains.bogus=1", ("gains.bogus", "unknown key")),
    ],
)
def test_overrides_are_validated_like_the_file(override: str, fragments: tuple[str, ...]) -> None:
    with pytest.raises(ScenarioError) as info:
        load_scenario("paper", [override])
    message = str(info.value)
    for fragment in fragments:
        assert fragment in message, (fragment, message)
    if "unknown key" not in fragments:
        assert "paper.toml" in message  # the file the override was applied to
        assert "--set" in message


def test_scenario_values_are_plain_and_finite() -> None:
    for name in SHIPPED:
        s = load_scenario(name)
        for section in (s.simulation, s.gains, s.approximator, s.adaptation):
            for f in dataclasses.fields(section):
                value = getattr(section, f.name)
                if isinstance(value, float):
                    assert math.isfinite(value), (name, f.name)


@pytest.mark.parametrize(
    ("override", "key", "bound"),
    [
        ("approximator.N=100000000", "approximator.N", "in [1, 500]"),
        ("approximator.n_terms=0", "approximator.n_terms", "in [1, 500]"),
        ("simulation.output_rate=1e12", "simulation.output_rate", "in [1e-3, 1e5]"),
    ],
)
def test_sizes_that_would_exhaust_memory_are_refused(override: str, key: str, bound: str) -> None:
    with pytest.raises(ScenarioError) as info:
        load_scenario("paper", [override])
    assert key in str(info.value) and bound in str(info.value)


def test_set_none_unsets_a_numeric_key_so_a_sampled_scenario_runs_continuous():
    """``--set KEY=none`` reads the file as if it had no KEY (numeric keys only)."""
    continuous = load_scenario(
        "paper-sampled-1khz",
        ["simulation.mode=continuous", "simulation.rate=none", "simulation.delay_samples=0",
         "gains.internal_force_law=paper"],
    )  # fmt: skip
    assert continuous.simulation.mode == "continuous" and continuous.simulation.rate is None
    with pytest.raises(ScenarioError, match=r"--set simulation.rate=none"):
        load_scenario("paper-sampled-1khz", ["simulation.mode=continuous",
                                                "simulation.delay_samples=0",
                                                "gains.internal_force_law=paper"])  # fmt: skip
    with pytest.raises(ScenarioError, match=r"simulation\.mode = .none. is not valid"):  # a choice
        load_scenario("paper", ["simulation.mode=none"])
