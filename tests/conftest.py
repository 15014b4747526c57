"""Shared fixtures: scenes are compiled once per session (compiling costs ~0.1 s)."""

import functools

import pytest

from cc_viz import scene


@functools.cache
def _scene(name: str, required: tuple[str, ...]) -> scene.Scene:
    return scene.load_scene(name, required)


@pytest.fixture
def table_scene() -> scene.Scene:
    return _scene("table.xml", ())


@pytest.fixture
def three_scene() -> scene.Scene:
    return _scene("table_wall_obstacle.xml", ("wall", "obstacle"))
