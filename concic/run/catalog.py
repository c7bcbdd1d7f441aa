"""What the shipped scenarios are: name, description, vehicle, plant and controller of each.

Read from the files themselves (validated as ``concic run`` would, less the checks that need
the controller registry or the path built), so the listing can never disagree with a run.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from concic.run.scenario import read_scenario_file, scenario_from_mapping
from concic.run.shipped import shipped_scenarios


@dataclass(frozen=True)
class ShippedScenario:
    """One shipped scenario as listed; ``name`` is what ``concic run NAME`` takes."""

    name: str
    description: str
    vehicle: str
    plant: str
    controller: str
    file: str

    def to_dict(self) -> dict[str, str]:
        return asdict(self)

    @property
    def summary(self) -> str:
        """The description's first sentence, on one line."""
        text = " ".join(self.description.split())
        end = text.find(". ")
        return text if end < 0 else text[: end + 1]


def list_shipped() -> list[ShippedScenario]:
    """Every shipped scenario, sorted by name."""
    out = []
    for name, path in shipped_scenarios().items():
        data = read_scenario_file(path)
        scenario = scenario_from_mapping(data, str(path), base_dir=path.parent, check_refs=False)
        out.append(
            ShippedScenario(
                name=name,
                description=scenario.description,
                vehicle=scenario.vehicle.name,
                plant=scenario.plant,
                controller=scenario.controller.name,
                file=str(path),
            )
        )
    return out
