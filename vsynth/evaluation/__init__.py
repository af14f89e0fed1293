"""Evaluation: metrics, baselines, held-out evaluation, scoring."""
