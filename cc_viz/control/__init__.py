"""The hybrid impedance law, blend, forward model, contact detection and the compiled step (Eqs. 2, 3, 6)."""
