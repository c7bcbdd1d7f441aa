"""Run layer: scenario files, the closed loop that owns time, scenario inputs and metrics."""
