"""What a scenario's plant_options may hold: each plant kind takes the keyword options of its
class, and refuses any other by name, listing the ones it takes."""

from __future__ import annotations

import inspect

import pytest

from concic.core.errors import InputError
from concic.core.resources import scenarios_dir
from concic.plants import PLANT_KINDS, make_plant, plant_options
from concic.run.runner import make_scenario_plant
from concic.run.scenario import load_scenario
from concic.vehicles import PRESETS


def _defaults(kind: str) -> dict:
    """Each listed option at the default its class declares (read independently: the
    signatures of the classes the plant is built from)."""
    plant = make_plant(kind, PRESETS["concic3"], 0.001)
    found = {}
    for cls in type(plant).__mro__:
        init = cls.__dict__.get("__init__")
        if init is not None:
            for p in inspect.signature(init).parameters.values():
                if p.name in plant_options(kind) and p.name not in found:
                    found[p.name] = p.default
    return found


@pytest.mark.parametrize("kind", list(PLANT_KINDS))
def test_every_listed_option_is_taken_and_an_unknown_one_refused(kind):
    defaults = _defaults(kind)
    assert set(defaults) == set(plant_options(kind))
    make_plant(kind, PRESETS["concic3"], 0.001, **defaults)  # all of them at once
    with pytest.raises(InputError) as caught:
        make_plant(kind, PRESETS["concic3"], 0.001, warp_factor=9)
    assert caught.value.field == "options.warp_factor"
    assert all(name in caught.value.message for name in plant_options(kind))


def test_a_scenario_names_the_unknown_option_and_the_kind_fixed_one():
    for overrides, field in (
        (("plant_options.bogus=1",), "plant_options.bogus"),
        (("plant=nonlinear3", "plant_options.roll=false"), "plant_options.roll"),
    ):
        scenario = load_scenario(scenarios_dir() / "circle.toml", overrides)
        with pytest.raises(InputError) as caught:
            make_scenario_plant(scenario)
        assert caught.value.field == field and "\n" not in str(caught.value)
