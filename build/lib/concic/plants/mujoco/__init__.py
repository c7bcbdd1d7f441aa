"""MuJoCo plant: Vehicle -> MJCF builder (model, compose), tyre-force kernel (tyres), plant."""
