"""Bayesian interaction primitives: an ensemble Kalman filter over phase, phase velocity and basis weights."""
