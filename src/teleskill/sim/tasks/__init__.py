"""Simulated tasks: pouring, pick-and-place, multi-skill (see registry)."""
