"""Behaviour cloning: an MLP with dropout from observation features to the action (the baseline)."""
