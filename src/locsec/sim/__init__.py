"""Simulation: the closed-loop step, the Monte Carlo rollout, its results and metrics."""
