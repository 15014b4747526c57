"""Math tests, no physics (a package, so its module names may repeat those of tests/sim)."""
