"""Scenarios (texts, overrides) shared by several test modules."""

# a short kinematic run on a line, the base of the sweep tests ({duration}: simulated s)
SWEEP_BASE = """
name = "base"
plant = "kinematic"
[vehicle]
preset = "tricycle"
[path]
shape = "line"
length_m = 30.0
[speed]
speed_mps = 1.0
[initial]
offset_m = 0.1
[controller]
name = "proportional"
[simulation]
duration_s = {duration}
physics_dt_s = 0.002
control_dt_s = 0.02
"""


# car_os above its critical speed (sqrt(-1/K) = 50.4 m/s) on the linear model: it spins
def spinning_car(duration_s: float) -> tuple[str, ...]:
    return (
        "plant=linear2",
        "vehicle.preset=car_os",
        "vehicle.overrides.max_speed_mps=60",
        "speed.speed_mps=58",
        "path.radius_m=1500",
        f"simulation.duration_s={duration_s}",
    )
