"""Look at a scene in the browser: the Panda swinging joint 1, a sample belief region and path.

    python examples/view_scene.py [--env table_wall_obstacle.xml] [--low-poly] [--port 8080]

A plain kinematic sweep (set qpos, mj_kinematics), no controller, paced by the wall clock: this
is only a viewer check. The end-effector trace is coloured by a made-up phase so the palette shows.
"""

from __future__ import annotations

import time

import mujoco
import numpy as np
import tyro
import viser

from cc_viz.model import robot, scene
from cc_viz.viz.overlays import BeliefOverlay, PathOverlay
from cc_viz.viz.trace_overlays import TraceOverlay
from cc_viz.viz.scene_view import SceneView


def sample_path() -> np.ndarray:
    """A zig-zag down to the table in front of the robot: (N, 3) [m]."""
    knots = np.array([[0.35, -0.1, 0.35], [0.45, -0.05, 0.08], [0.5, 0.0, 0.2], [0.6, 0.05, 0.0]])
    return np.concatenate([np.linspace(a, b, 40, endpoint=False) for a, b in zip(knots[:-1], knots[1:])]
                          + [knots[-1:]])


def main(env: str = "table_wall_obstacle.xml", low_poly: bool = False, port: int = 8080,
         host: str = "0.0.0.0", duration_s: float = 0.0) -> None:
    """Serve the scene view.

    Args:
        env: environment file (a name in cc_viz/scenes/ or a path).
        low_poly: draw the collision meshes instead of the visual ones.
        port: HTTP/websocket port (a busy port moves up; the URL printed is the real one).
        host: interface to listen on.
        duration_s: stop after this long [s]; 0 runs until Ctrl-C.
    """
    sc = scene.load_scene(env)
    server = viser.ViserServer(host=host, port=port, verbose=False)
    view = SceneView(server, sc, low_poly=low_poly)

    # A sample belief about the table contact: mean 3 cm off, lambda for 95 % confidence (3 dof).
    mean = np.array([0.58, 0.03, 0.01])
    cov = np.array([[4e-3, 1e-3, 0.0], [1e-3, 2e-3, 0.0], [0.0, 0.0, 5e-4]])
    lam = 7.815
    belief = BeliefOverlay(server, "/beliefs/table", (230, 80, 40))
    belief.set_from_covariance(mean, cov, lam)
    belief.add_true_point([0.6, 0.05, 0.0])

    pts = sample_path()
    d = pts - mean
    inside = np.einsum("ni,ij,nj->n", d, np.linalg.inv(cov), d) <= lam
    first = int(np.argmax(inside)) if inside.any() else None
    PathOverlay(server, "/path").set_path(pts, [inside], [(230, 80, 40)],
                                          [pts[first] if first is not None else None])
    trace = TraceOverlay(server, "/trace", max_points=600, flush_every=5)

    print(f"cc-viz scene view of {sc.path.name}: http://localhost:{server.get_port()}", flush=True)
    data = sc.make_data()
    q = robot.Q_READY.copy()
    t0 = time.monotonic()
    dt = 1.0 / 30.0
    try:
        while duration_s <= 0 or time.monotonic() - t0 < duration_s:
            t = time.monotonic() - t0
            q[0] = robot.Q_READY[0] + 0.6 * np.sin(2 * np.pi * t / 8.0)
            data.qpos[sc.qpos_adr] = q
            mujoco.mj_kinematics(sc.model, data)
            with server.atomic():
                view.update(data)
                trace.append(data.site_xpos[sc.ee_site], int(t / 2.0) % 4)
            time.sleep(dt)
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()


if __name__ == "__main__":
    tyro.cli(main)
