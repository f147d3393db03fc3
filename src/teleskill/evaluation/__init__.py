"""Evaluation harness: seeded trials, statistics, the paper's experiments and reports."""
