"""Lighter Panda meshes for recordings: vertex clustering, (cached per link by :func:`cc_viz.viz.scene_view.simplified_link_meshes`).

A replay page carries every mesh it draws; the visual meshes (~134,000 triangles) made a trial's
page 3.2 MB and its download slow, most of it in meshes a replay shows at a few hundred pixels.
:func:`cluster` snaps the vertices to a grid of ``cell_m`` cubes, merges each cube's vertices into
their mean and drops the triangles that collapse (the classic vertex-clustering simplification:
no extra dependency, a few ms per link). At :data:`RECORD_CELL_M` (8 mm) the arm keeps its shape and
its colours (each colour part separately) with 18 % of the triangles (24,500 of 133,700).
"""

from __future__ import annotations

import numpy as np

#: The grid [m] recordings simplify the visual meshes with (the Panda's links are 0.1-0.3 m).
RECORD_CELL_M = 0.008


def cluster(vertices: np.ndarray, faces: np.ndarray, cell_m: float) -> tuple[np.ndarray, np.ndarray]:
    """The mesh (``vertices`` (V, 3) [m], ``faces`` (F, 3)) with the vertices of each ``cell_m``
    cube merged into their mean; triangles left with fewer than three corners, and repeated ones,
    are dropped. Returns (vertices float32, faces uint32)."""
    if not cell_m > 0:
        raise ValueError(f"cell_m must be > 0, got {cell_m}")
    vertices = np.asarray(vertices, float)
    faces = np.asarray(faces, np.int64)
    if len(vertices) == 0 or len(faces) == 0:
        return vertices.astype(np.float32), faces.astype(np.uint32)
    cells = np.floor(vertices / cell_m).astype(np.int64)
    _keys, inverse = np.unique(cells, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    counts = np.bincount(inverse)
    merged = np.zeros((len(counts), 3))
    np.add.at(merged, inverse, vertices)
    merged /= counts[:, None]
    f = inverse[faces]
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
    if len(f):   # the same triangle from several collapsed ones: once (rotated copies are the same)
        roll = np.argmin(f, axis=1)
        f = np.stack([f[np.arange(len(f)), (roll + k) % 3] for k in range(3)], axis=1)
        f = np.unique(f, axis=0)
    used = np.unique(f)
    remap = np.full(len(merged), -1, np.int64)
    remap[used] = np.arange(len(used))
    return merged[used].astype(np.float32), remap[f].astype(np.uint32)
