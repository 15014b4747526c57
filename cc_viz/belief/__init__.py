"""Contact beliefs: Kalman filters over contact positions, anticipated regions, lambda(confidence) (Eqs. 1, 5)."""
