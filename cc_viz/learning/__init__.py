"""Approach-velocity learning, the experiment across trials, its history and saved runs."""
