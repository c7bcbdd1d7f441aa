"""MuJoCo testbed: Vehicle -> MJCF builder (model), tyre-force kernel (tyres), plant (plant)."""
