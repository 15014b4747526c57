"""The session that the browser steers: commands, the simulation loop, views (no viser)."""
