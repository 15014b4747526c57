"""Headless MuJoCo tests (a package, so its module names may repeat those of tests/unit)."""
