"""Experiment scripts: sweeps, benchmarks, statistics and plots."""
