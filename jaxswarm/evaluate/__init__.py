"""Baselines and judging (jitted): random walk, nearest-frontier heuristic, greedy flights."""
