"""`mountaincar`: gymnasium MountainCar-v0 trajectories grouped bottom / middle / top, described by
templated sentences. `suite` (schema, options), `env` (environment, scripted drivers)."""
