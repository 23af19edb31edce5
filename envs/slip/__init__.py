"""`slip`: tactile slip control at 100 Hz. `suite` (schema, options, per-object report), `env`
(trial, demonstration, loosening grid search), `world` (parallel-jaw grip physics), `objects`
(the research's eight objects and two extra training objects), `calibration.json` (the grid
search's result)."""
