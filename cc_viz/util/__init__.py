"""Argument checks and atomic file writes: the helpers every layer may use (no simulator imports)."""
