"""`slip`: tactile slip control at 100 Hz. `suite` (schema, options, per-object report), `env`
(trial, demonstration, loosening grid search), `world` (parallel-jaw grip physics), `objects`
(the eight objects), `calibration.json` (the grid search's result)."""
