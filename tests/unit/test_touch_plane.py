"""The scene's geometric touch plane (what a contact's true position is judged against) equals the
generators' own truth, worked out from the task they wrote, over both families of tasks."""

import numpy as np
import pytest

from cc_viz.model import scene as scene_mod
from cc_viz.task.families import generate


@pytest.mark.parametrize("family", ["axis", "changing"])
@pytest.mark.parametrize("seed", range(8))
def test_the_touch_plane_is_the_generators_truth(family, seed):
    g = generate(seed, family)
    scene = scene_mod.load_scene(g.task.environment_path, g.task.required_geoms)
    rng = np.random.default_rng(seed)
    for t in g.truth:
        n, d = scene.touch_plane(t.surface, -t.normal)  # the tool comes in against the normal
        np.testing.assert_allclose(n, t.normal, atol=1e-9)
        for p in rng.normal(t.point_m, 0.05, (5, 3)):
            assert n @ p - d == pytest.approx(t.error_m(p), abs=1e-7)
        # the face a contact point lies on (what the judge picks), here where the tip touches it
        touch = np.asarray(t.point_m) - t.normal * scene.model.geom_size[scene.tip_geom][0]
        n2, d2 = scene.touch_plane(t.surface, np.zeros(3), at=touch)
        np.testing.assert_allclose(n2, n, atol=1e-9)
        assert d2 == pytest.approx(d, abs=1e-9)


def test_a_shape_without_faces_has_no_touch_plane(table_scene):
    assert table_scene.touch_plane("no such geom", np.array([0.0, 0.0, -1.0])) is None
    assert table_scene.touch_plane("table", np.array([0.0, 0.0, -1.0]))[1] == pytest.approx(0.015)
