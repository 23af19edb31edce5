"""Basis-function movement primitives shared by BIP and ProMP: `basis` (Gaussian, sigmoidal,
polynomial), `representation` (scaling and per-demo weights), `configuration_primitives` and
`modeling_primitives` (`PrimitivePolicy`: fitting, commands, release)."""
