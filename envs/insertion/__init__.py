"""`insertion`: bimanual four-peg insertion. `suite` (schema, options), `env` (environment,
disturbance hooks, recorded demonstration), `world` (bracket grasp, relay, success), `scene`
(bracket and pegs), `expert` (teleop and kinesthetic demonstrators)."""
