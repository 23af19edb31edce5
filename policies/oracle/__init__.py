"""Scripted tabletop oracle: the expert's motions aimed by the annotations (proves the evaluation path)."""
