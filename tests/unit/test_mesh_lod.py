"""Vertex clustering of the recordings' meshes (cc_viz.viz.mesh_lod): fewer triangles, the shape
kept to within a grid cell, valid indices, and nothing left of a mesh smaller than a cell."""

import numpy as np
import pytest
import trimesh

from cc_viz.viz import mesh_lod


def test_a_fine_sphere_keeps_its_shape_with_fewer_triangles():
    m = trimesh.creation.icosphere(subdivisions=5, radius=0.05)     # 20,480 triangles, ~1.5 mm apart
    v, f = mesh_lod.cluster(m.vertices, m.faces, 0.008)
    assert v.dtype == np.float32 and f.dtype == np.uint32
    assert 100 < len(f) < len(m.faces) / 5
    assert f.max() < len(v) and len(np.unique(f)) == len(v)          # every vertex used, every index valid
    r = np.linalg.norm(v, axis=1)
    assert np.all(np.abs(r - 0.05) < 0.008 * np.sqrt(3))             # within a cell's diagonal of the surface
    assert np.all(f[:, 0] != f[:, 1]) and np.all(f[:, 1] != f[:, 2]) and np.all(f[:, 0] != f[:, 2])
    rolled = {tuple(np.roll(t, -int(np.argmin(t)))) for t in f}
    assert len(rolled) == len(f)                                      # no triangle twice


def test_a_mesh_inside_one_cell_vanishes_and_a_bad_cell_is_refused():
    m = trimesh.creation.box(extents=(0.001, 0.001, 0.001))
    v, f = mesh_lod.cluster(m.vertices + 0.0105, m.faces, 0.01)
    assert len(f) == 0 and len(v) == 0
    with pytest.raises(ValueError, match="cell_m"):
        mesh_lod.cluster(m.vertices, m.faces, 0.0)
