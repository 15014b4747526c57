"""Shared fixtures: scenes are compiled once per session (compiling costs ~0.1 s)."""

import functools
import pathlib
import sys

import pytest

from cc_viz.model import scene

sys.path.insert(0, str(pathlib.Path(__file__).parent))  # tests/oracles.py: `import oracles`


@functools.cache
def _scene(name: str, required: tuple[str, ...]) -> scene.Scene:
    return scene.load_scene(name, required)


@pytest.fixture
def table_scene() -> scene.Scene:
    return _scene("table.xml", ())


@pytest.fixture
def three_scene() -> scene.Scene:
    return _scene("table_wall_obstacle.xml", ("wall", "obstacle"))
