"""The command line's options (``cc-viz --help``): one flat set for the app and headless runs.

Its own module, below the command line (:mod:`cc_viz.cli`) that dispatches to the runs and the app:
headless runs, sweeps and the app read their options from here without importing the command line.
"""

from __future__ import annotations

import pathlib
from dataclasses import dataclass
from typing import Annotated, Literal, Optional

import tyro

DEFAULT_TRIALS = 5


@dataclass(frozen=True)
class Args:
    """cc-viz: changing-contact manipulation on a simulated Franka Panda.

    Without --headless, starts the browser app and prints its URL. With --headless, runs trials
    (or one of the paper's experiments) and writes summary.json, trials.csv and figures to --out.
    """

    headless: bool = False
    """Run trials without the browser app."""
    task: Optional[str] = None
    """A built-in task name (zigzag, approach, three_contacts) or the path of a task file (.toml).
    Default three_contacts (or, with --resume, the resumed run's task)."""
    generated: Optional[int] = None
    """Run the generated task of this seed (cc_viz.task.generate) instead of --task: its files are
    written to runs/generated/generated_<seed>.toml/.xml and run as --task would run them."""
    family: str = "axis"
    """The family of --generated / --write-generated: axis (three_contacts in new geometry) or
    changing (ramps, tilted and turning tools, lift-offs and re-touches, rough, stiff, soft)."""
    write_generated: Optional[int] = None
    """Write the generated task of this seed as TOML + XML into --out (default runs/generated)
    and exit."""
    trials: Optional[int] = None
    """Number of trials (headless; default 5, or with --resume the rest of the resumed run)."""
    seed: Optional[int] = None
    """Random seed of the sensor noise (default: the task file's)."""
    out: Optional[pathlib.Path] = None
    """Output directory of a headless run (default: runs/<task>-<controller>; with --resume, the
    resumed directory). App: saves every task's trials in <out>/<task>/ (default runs/app), never
    over an existing state.json or a directory another run is writing (<task>-2, ... instead); a
    headless run on a directory another run is writing is refused."""
    resume: Optional[pathlib.Path] = None
    """Continue the run saved in this directory (its state.json) after its last completed trial
    (headless and app; the app keeps saving there)."""
    controller: Literal["framework", "reactive", "cautious"] = "framework"
    """The framework, or a baseline: reactive (no prediction) or cautious (whole path slow)."""
    experiment: Optional[Literal["h1", "h2", "h3"]] = None
    """Run one of the paper's experiments headless: h1 zigzag, h2 approach/impact, h3 three contacts."""
    paper: bool = False
    """--experiment h1 / h3: the paper's configuration (zigzag_paper / three_contacts_paper: the paper's
    initial std, 0.175 m for H1, 0.3/0.2/0.2 m for H3, and a measurement noise that shrinks H1's
    belief as the paper's did, 0.175 -> 0.07 m over three trials)."""
    seeds: Optional[str] = None
    """Sweep (headless): run the task, or --experiment, once per seed: N (seeds 0..N-1), A-B
    (inclusive) or a comma list of those (0-9,20). Results merge into --out (default
    runs/sweep-<task> or runs/<experiment>-seeds); re-running the same command resumes."""
    sweep: Annotated[tuple[str, ...], tyro.conf.UseAppendAction] = ()
    """Sweep (headless): KEY=V1,V2,... over a task-file field, repeatable (a grid): controller.<field>,
    noise.<field>, contact.<name|*>.<field> (target_force_n, beta, std_m, ...); e.g.
    --sweep controller.confidence=0.8,0.9,0.95."""
    jobs: Optional[int] = None
    """Sweep: local worker processes (default: every core)."""
    ray_address: Optional[str] = None
    """Sweep: run on the Ray cluster at this address (e.g. auto, 10.0.0.1:6379), or 'local' to
    start a local Ray instance (needs the extra: pip install -e .[ray])."""
    ray: Optional[Literal["local"]] = None
    """Sweep: --ray local is --ray-address local."""
    host: str = "127.0.0.1"
    """App: interface to bind (loopback by default)."""
    port: int = 8080
    """App: port (0 picks a free one)."""
    low_poly: bool = False
    """App: draw the Panda with its low-poly collision meshes."""
    format: str = "png"
    """Headless, experiments and sweeps: the figures' formats, comma-separated from png, pdf, svg
    (e.g. png,pdf: each figure in both)."""
    record: bool = False
    """Headless: also write every trial as a replay into the run directory, <task>-trial-NNN.viser and
    <task>-trial-NNN.html (a standalone page that plays the trial with its charts; no server needed)."""
    video: bool = False
    """Headless: also write every trial as an mp4 into the run directory, <task>-trial-NNN.mp4 (MuJoCo's
    offscreen renderer: needs EGL or OSMesa, see the docs; P and the belief regions drawn)."""
    warmup: bool = False
    """Compile the control kernels now (the first start after an install does it otherwise, ~20 s)
    and exit; later starts load them from numba's disk cache in ~1 s."""


def parse(argv: list[str] | None = None) -> Args:
    """Parse the command line (exits with status 2 and a message naming the option on bad input)."""
    return tyro.cli(Args, args=argv)

def raise_interrupt(signum, frame) -> None:
    """Signal handler (for SIGTERM): stop the way Ctrl-C does, through KeyboardInterrupt."""
    raise KeyboardInterrupt
