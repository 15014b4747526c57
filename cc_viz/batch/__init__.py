"""Headless runs, sweeps (local pool, Ray), the paper's experiments, figures and replays."""
