"""Tabletop object detector: a small CenterNet trained here on rendered frames.

It returns class, box, score and a region feature per detection."""
