"""Trajectories (position + orientation), the C-infinity profile, retiming and the plan of a trial (Eq. 7)."""
