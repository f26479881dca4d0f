"""Scenario loading and validation: every problem is one line naming the file and key."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from toolkit import DEG
from toolkit.config import SCENARIO_NAMES, filter_config, load_scenario, scenario_from_toml
from toolkit.errors import ConfigError


def test_paper_scenario_holds_model_parameters() -> None:
    s = load_scenario("paper")
    # docs/model.md eq. 106: n = 0.0011068 rad/s for 500 km
    assert math.isclose(s.orbit.mean_motion_rad_s, 0.0011068, rel_tol=1e-4)
    a_p, a_i, a_d = s.control.gains
    assert (round(a_d, 4), round(a_p, 4), round(a_i, 4)) == (0.3998, 0.0746, 0.0045)
    f = filter_config(s)
    assert f.t_gyro_s == 0.1 and f.t_update_s == 3.0
    assert math.isclose(f.sigma_n[0], 0.0667 * DEG)
    assert "paper" in SCENARIO_NAMES


def test_round_trip_through_toml_text() -> None:
    s = load_scenario("paper")
    assert scenario_from_toml(s.source_toml) == s


def test_user_file_overrides_subset(tmp_path: Path) -> None:
    p = tmp_path / "mine.toml"
    p.write_text('base = "paper"\n[estimator]\nt_update_s = 10.0\n[scenario]\nname = "mine"\n')
    s = load_scenario(p)
    assert s.estimator.t_update_s == 10.0 and s.scenario.name == "mine"
    assert s.gyro == load_scenario("paper").gyro


@pytest.mark.parametrize(
    ("body", "needle"),
    [
        ("[gyro]\nfoo = 1\n", "[gyro].foo"),
        ("[gyro]\narw_rad_per_sqrt_s = -1.0\n", "[gyro].arw_rad_per_sqrt_s must be >= 0"),
        ("[rates]\ngyro_hz = 0\n", "[rates].gyro_hz must be > 0"),
        ("[rates]\ngyro_hz = 'fast'\n", "[rates].gyro_hz must be a number"),
        ("[estimator]\nonboard = 'magic'\n", "[estimator].onboard must be one of"),
        ("[bogus]\nx = 1\n", "unknown table [bogus]"),
        ("[estimator]\nt_update_s = 2.5\n", "[estimator].t_update_s must be a whole multiple"),
        (
            "[spacecraft]\ninertia_kg_m2 = [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]]\n",
            "positive definite",
        ),
        ("[orbit]\neccentricity = 0.1\n", "[orbit].eccentricity must be 0"),
        ("[gyro\n", "not valid TOML"),
    ],
)
def test_bad_values_name_file_and_key(tmp_path: Path, body: str, needle: str) -> None:
    p = tmp_path / "bad.toml"
    p.write_text(body)
    with pytest.raises(ConfigError) as exc:
        load_scenario(p)
    msg = str(exc.value)
    assert needle in msg and str(p) in msg and "\n" not in msg


def test_unknown_scenario_name_lists_choices() -> None:
    with pytest.raises(ConfigError, match="choose one of"):
        load_scenario("nope")
