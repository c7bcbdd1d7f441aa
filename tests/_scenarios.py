"""Scenario texts shared by several test modules."""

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
