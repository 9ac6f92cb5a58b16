"""The current parameters and scenario keys defined once: the Gauss-Markov speed and direction fields, the
depth-profile fields, the Gauss-Markov keys of ``[current]`` and ``[open_loop.current]`` and the refusal of a
key the table's model does not take; the tables keep their key order (that of their error messages)."""

from __future__ import annotations

from dataclasses import fields

import pytest

from shoal.environment.currents import GaussMarkovParams, GaussMarkovSpeedDirection
from shoal.environment.currents3d import GaussMarkovCurrent3D, ShearCurrent3D
from shoal.errors import ScenarioError
from shoal.models.current3d import ProfileCurrent3D, ProfileParams
from shoal.scenarios.current_keys import GaussMarkovKeys
from shoal.scenarios.onboard_section import CurrentSection, current_spec
from shoal.scenarios.open_loop_section import OpenLoopCurrent

GM = ("mean_speed", "speed_sigma", "speed_mu", "speed_min", "speed_max",
      "mean_direction", "direction_sigma", "direction_mu", "direction_min", "direction_max")  # fmt: skip


def _defaults(cls: type) -> dict[str, object]:
    return {f.name: f.default for f in fields(cls)}


def test_the_gauss_markov_fields_and_defaults_are_one_definition() -> None:
    base = _defaults(GaussMarkovSpeedDirection)
    assert tuple(base) == GM and tuple(GaussMarkovKeys.model_fields) == GM
    assert _defaults(GaussMarkovParams) == base
    three = _defaults(GaussMarkovCurrent3D)
    assert list(three)[: len(GM)] == list(GM) and {k: three[k] for k in GM} == base
    assert GaussMarkovParams().mean_speed == GaussMarkovCurrent3D().mean_speed == 0.2


def test_the_profile_fields_are_one_definition_and_the_field_takes_them_all() -> None:
    assert _defaults(ShearCurrent3D) == _defaults(ProfileCurrent3D) == _defaults(ProfileParams)
    shear = ShearCurrent3D(profile="power", surface_speed=0.8, depth=40.0, exponent=0.2, direction=0.3, vertical_angle=0.1)
    assert shear.field() == ProfileCurrent3D("power", 0.8, 0.0, 40.0, 0.2, 0.3, 0.1)
    assert shear.kernel_record().values == {f.name: getattr(shear, f.name) for f in fields(ProfileParams)}


def test_the_current_tables_keep_their_key_order() -> None:
    assert tuple(CurrentSection.model_fields) == (
        "model", "speed", "direction", "surface_speed", "shear", "vx", "vy", *GM, "depth", "seed", "known",
    )  # fmt: skip
    assert tuple(OpenLoopCurrent.model_fields) == (
        "model", "speed", "direction_deg", "direction", "vertical_angle", "profile", "surface_speed", "shear", "depth",
        "exponent", *GM, "mean_vertical_angle", "vertical_angle_sigma", "vertical_angle_mu", "vertical_angle_min",
        "vertical_angle_max", "seed",
    )  # fmt: skip


@pytest.mark.parametrize(
    ("raw", "key"),
    [
        ({"model": "constant", "speed": 0.2, "shear": 0.01}, "current.shear"),
        ({"model": "shear", "mean_speed": 0.2, "vx": "1"}, "current.vx"),  # the first of two in the table's order
        ({"model": "gauss_markov", "speed": 0.2}, "current.speed"),
    ],
)
def test_a_key_of_another_model_is_refused_by_name(raw: dict[str, object], key: str) -> None:
    with pytest.raises(ScenarioError, match="is not a key of model") as err:
        current_spec(CurrentSection.model_validate(raw), 3, "x.toml")
    assert err.value.key == key
