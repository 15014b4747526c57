"""The one place physics is stepped: a MuJoCo scene with seeded sensor noise.

A trial's steps run compiled (``kernels.run_steps``): ``Simulator.compiled`` hands the loop MuJoCo's
C ``mj_step1``/``mj_step2`` and the views of the data a step reads and writes, and
``Simulator.after_compiled`` takes back what it changed. ``Simulator.step`` steps it from Python
(no controller: tests, the scene's own checks).

The controller sees what a real robot would: joint encoders (optionally noisy) and the wrist F/T
sensor (optionally noisy, world frame), one reading of both a step (a row of the sensor noise
block: F/T then encoders). Ground truth (the true pose, the tool's contacts) is read by
``cc_viz.model.truth.Truth``, for judging and display, never by the controller.
"""

from __future__ import annotations

import ctypes
import functools
import math
import pathlib
import mujoco
import numpy as np

from cc_viz.model import robot
from cc_viz.model.scene import Scene, sensor_force_world


class Simulator:
    """Steps a scene at its timestep (1 ms) with torque control.

    Args:
        scene: the compiled scene.
        q0: (7,) start joint angles [rad].
        ft_noise_n: standard deviation of the F/T force noise per axis [N].
        encoder_noise_rad: standard deviation of the joint encoder noise [rad].
        seed: seeds the noise; the same seed reproduces a run exactly.
    """

    def __init__(self, scene: Scene, q0: np.ndarray = robot.Q_READY, ft_noise_n: float = 0.0,
                 encoder_noise_rad: float = 0.0, seed: int = 0):
        self.scene = scene
        self.model = scene.model
        self.data = mujoco.MjData(self.model)
        self._views()
        self.ft_noise_n = float(ft_noise_n)
        self.encoder_noise_rad = float(encoder_noise_rad)
        self.rng = np.random.default_rng(seed)
        self._scale = np.array([self.ft_noise_n] * 3 + [self.encoder_noise_rad] * 7)
        self._block, self._block_i = _NO_BLOCK, 0  # sensor noise drawn ahead (rows: readings)
        self._qa, self._va = scene.qpos_adr, scene.dof_adr
        self._dt = float(self.model.opt.timestep)
        # The arm's joints in qpos / qvel as slices when contiguous (as in every scene here): read
        # every step, they should not cost a fancy index.
        self._qi, self._vi = _as_index(self._qa), _as_index(self._va)
        self.reset(q0)

    def reset(self, q0: np.ndarray = robot.Q_READY, seed=None) -> None:
        """Arm at rest at q0, time zero; a new noise stream from ``seed`` if given, else it continues.

        Args:
            seed: anything ``numpy.random.default_rng`` takes, e.g. (task seed, trial index):
                then a trial's noise depends on nothing but those two, so a resumed run draws
                exactly the noise an uninterrupted one would.
        """
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[self._qa] = q0
        mujoco.mj_forward(self.model, self.data)
        self._force = None
        self._compiled = None
        if seed is not None:
            self.rng = np.random.default_rng(seed)
            self._block, self._block_i = _NO_BLOCK, 0

    def use_scene(self, scene: Scene, data: mujoco.MjData) -> None:
        """Continue on a recompiled scene (same structure and ids, e.g. an environment geom moved)."""
        self.scene, self.model, self.data = scene, scene.model, data
        self._views()
        self._force = None
        self._compiled = None

    def _views(self) -> None:
        """What every step reads and writes of the data, as views kept (MuJoCo writes in place;
        each ``data.qpos`` makes a new view)."""
        self._ft = self.scene.ft_views(self.data)
        self._ctrl, self._qpos, self._qvel = self.data.ctrl, self.data.qpos, self.data.qvel

    @property
    def time(self) -> float:
        return float(self.data.time)

    @property
    def dt(self) -> float:
        """The model's timestep [s] (read once: the trial asks for it several times a step)."""
        return self._dt

    def step(self, torque: np.ndarray) -> None:
        """Apply joint torques [Nm] (the motors clip them to the Panda's limits) for one step."""
        self._ctrl[:] = torque
        mujoco.mj_step(self.model, self.data)
        self._force = None

    # What the controller sees.
    @property
    def noisy(self) -> bool:
        """Whether a sensor has noise (then each reading takes a row of the noise block)."""
        return bool(self._scale.any())

    def _noise_row(self) -> np.ndarray:
        """The next reading's noise (10,): F/T [N] x3, then encoders [rad] x7."""
        block, i = self.noise_block()
        self._block_i = i + 1
        return block[i]

    def measured_joint_angles(self) -> np.ndarray:
        """Encoder reading: true angles plus seeded Gaussian noise [rad]."""
        q = self._qpos[self._qi].copy()
        if self.noisy:
            q += self._noise_row()[3:]
        return q

    def measured_force(self) -> np.ndarray:
        """External force on the tool in world frame [N], from the F/T sensor, with seeded noise."""
        f = self.true_force()
        return f + self._noise_row()[:3] if self.noisy else f.copy()

    def true_force(self) -> np.ndarray:
        """The F/T sensor's noise-free reading (``Scene.external_force_world``) [N], world frame:
        computed once per state (the trial records it after a step and reads it before the next).
        Do not modify the returned array."""
        if self._force is None:
            self._force = sensor_force_world(*self._ft)
        return self._force

    def compiled(self) -> tuple:
        """(MuJoCo's C functions and ids, views of the data) as ``kernels.run_steps`` takes them: the
        one place a trial's physics is stepped (``mj_step1``, the control, ``mj_step2``).

        Through the C call a MuJoCo error (``mju_error``) would end the process where the bindings
        raise it as an exception; a step reports what can go wrong (a bad state, a full arena) as
        warnings and goes on."""
        if self._compiled is None:  # (made anew after reset and use_scene)
            fns = _c_functions()
            if fns is None:
                raise RuntimeError(f"MuJoCo's C library (version {mujoco.mj_versionString()}) was not found beside "
                                   f"its Python bindings in {pathlib.Path(mujoco.__file__).parent}")
            m, d, sc = self.model, self.data, self.scene
            if m.nq != 7 or m.nv != 7 or not (isinstance(self._qi, slice) and self._qi.start == 0):
                raise ValueError(f"the scene must have the arm's 7 joints as its only degrees of freedom "
                                 f"(nq {m.nq}, nv {m.nv}): environments are static")
            jacs = (np.zeros((6, m.nv)), np.zeros((6, m.nv)))
            self._compiled = (fns + (m._address, d._address, int(sc.ee_site), int(m.site_bodyid[sc.ee_site])),
                              (self._qpos, self._qvel, self._ctrl, d.qfrc_bias, d.site_xpos, d.site_xmat,
                               self._ft[0], self._ft[1]) + jacs)
        return self._compiled

    def noise_block(self) -> tuple[np.ndarray, int]:
        """(the sensor noise drawn ahead (k, 10): a row per reading, F/T [N] then encoders [rad];
        its next row) with at least one row left; after a compiled loop, ``after_compiled`` takes
        back the next row. Drawn NOISE_BLOCK rows at a time (one call instead of one a step): rows
        of standard normals, so the stream does not depend on the block size."""
        if not self.noisy:
            return _NO_BLOCK, 0
        if self._block_i == len(self._block):
            self._block, self._block_i = self.rng.standard_normal((NOISE_BLOCK, 10)) * self._scale, 0
        return self._block, self._block_i

    def after_compiled(self, noise_i: int) -> None:
        """After a compiled loop: the next noise row it left."""
        if self.noisy:
            self._block_i = noise_i
        self._force = None  # the state moved on (true_force computes it again)

    def is_finite(self) -> bool:
        qpos, qvel = self.data.qpos, self.data.qvel
        if math.isfinite(qpos.sum() + qvel.sum()):  # cheap test; a NaN or inf makes the sum non-finite
            return True
        return bool(np.all(np.isfinite(qpos)) and np.all(np.isfinite(qvel)))  # overflow or really not finite


@functools.cache
def _c_functions():
    """MuJoCo's mj_step1, mj_step2, mj_jacSite, mj_jacDot and mj_solveM from the library its Python
    bindings load (the same file), as ctypes functions; None if not found. A library of another
    version (a file left by an upgrade) is passed over: its structs would not be the bindings'."""
    here = pathlib.Path(mujoco.__file__).parent
    p, i = ctypes.c_void_p, ctypes.c_int
    signatures = {"mj_step1": [p, p], "mj_step2": [p, p], "mj_jacSite": [p, p, p, p, i],
                  "mj_jacDot": [p, p, p, p, p, i], "mj_solveM": [p, p, p, p, i]}
    for pattern in ("libmujoco.so*", "libmujoco*.dylib", "mujoco.dll"):
        for path in sorted(here.glob(pattern)):
            try:
                lib = ctypes.CDLL(str(path))
                version = lib.mj_versionString
                fns = tuple(getattr(lib, name) for name in signatures)
            except (OSError, AttributeError):
                continue
            version.restype = ctypes.c_char_p
            if version().decode() != mujoco.mj_versionString():
                continue
            for fn, argtypes in zip(fns, signatures.values()):
                fn.argtypes, fn.restype = argtypes, None
            return fns
    return None


NOISE_BLOCK = 1024  # sensor readings' noise drawn at once
_NO_BLOCK = np.zeros((0, 10))


def _as_index(adr: np.ndarray) -> slice | np.ndarray:
    """A slice for contiguous increasing addresses, else the addresses themselves."""
    adr = np.asarray(adr)
    if len(adr) and np.array_equal(adr, np.arange(adr[0], adr[0] + len(adr))):
        return slice(int(adr[0]), int(adr[0]) + len(adr))
    return adr
