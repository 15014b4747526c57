"""Headless runs: ``python app.py --headless`` (trials of a task) and ``--experiment h1|h2|h3``.

After every trial a run rewrites, each atomically (temporary file, then rename), ``state.json``
(everything learned: beliefs, approach velocities, force-velocity data, forward model, trial
metrics), ``summary.json`` and ``trials.csv``, and writes the trial's 1 kHz series as
``trial_001.npz``, ... (:mod:`cc_viz.trial.series`); at the end the figures (PNG). ``--resume DIR``
continues from DIR/state.json exactly as if the run had not stopped (a trial's sensor noise
depends only on the seed and the trial's index). Ctrl-C or SIGTERM keeps the last completed
trial's state and marks the run as partial. Bad input (task file, arguments, resume directory) is
one message per problem on stderr and exit status 2, and nothing is written.
"""

from __future__ import annotations

import json
import pathlib
import signal
import sys

from cc_viz.batch import paper as paper_mod, replay, warmup
from cc_viz.batch.args import DEFAULT_TRIALS, Args, raise_interrupt
from cc_viz.batch.figures import parse_formats, run_figures
from cc_viz.batch.progress import Progress
from cc_viz.learning.experiment import Experiment
from cc_viz.learning.rundir import STATE_FILE, Busy, dir_name, load_run, lock_dir, write_run
from cc_viz.model import mjlog
from cc_viz.model.scene import SceneError
from cc_viz.task.load import DEFAULT_TASK, load_task, with_seed
from cc_viz.task.schema import TaskError
from cc_viz.trial import series
from cc_viz.util.atomic import write_atomic

EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130
EXIT_FAILED = 1  # a trial could not be run or saved (the trials before it are kept)


def main(args: Args) -> int:
    """Run what the arguments say; returns the process exit status."""
    if args.trials is not None and args.trials < 1:
        return _fail("--trials must be at least 1, got %d" % args.trials)
    if args.seed is not None and args.seed < 0:
        return _fail("--seed must be >= 0, got %d" % args.seed)
    try:
        formats = parse_formats(args.format)
    except ValueError as exc:
        return _fail(str(exc))
    if args.experiment:
        if args.resume:
            return _fail("--resume continues a run of trials; it does not apply to --experiment")
        out = args.out or pathlib.Path("runs") / (args.experiment + ("-paper" if args.paper else ""))
        return run_experiment(args.experiment, out, args.seed, formats, paper=args.paper)
    try:
        if args.resume:
            ex, requested = resume(args)
            out = args.out or args.resume
        else:
            task = with_seed(load_task(args.task or DEFAULT_TASK), args.seed)
            ex = Experiment(task, args.controller)
            requested = args.trials or DEFAULT_TRIALS
            out = args.out or pathlib.Path("runs") / dir_name(f"{task.name}-{args.controller}")  # never a path of the file's
    except (TaskError, SceneError, ValueError) as exc:
        return _fail(str(exc))
    except Exception as exc:  # noqa: BLE001 - building the experiment: no input ends in a traceback
        return _fail(f"{args.task or args.resume}: cannot be run ({type(exc).__name__}: {exc})")
    if args.video:
        from cc_viz.viz import video  # OpenGL is checked before anything runs: its lack is the usual error line

        try:
            video.check()
        except video.VideoError as exc:
            return _fail(f"--video: {exc}")
    return run_trials(ex, requested, out, record=args.record, formats=formats, video=args.video)


def resume(args: Args) -> tuple[Experiment, int]:
    """The experiment saved in args.resume and how many trials the run should have in total."""
    ex, state = load_run(args.resume, args.task, args.controller, args.seed)
    run = state.get("run", {})
    done = len(ex.trials)
    requested = done + args.trials if args.trials else max(int(run.get("trials_requested", done)), done)
    return ex, requested


def _load_step(ex: Experiment) -> None:
    """Load the compiled control step before the first trial; the first start after an install
    compiles it (~20 s), announced with progress (:mod:`cc_viz.batch.warmup`), not a silent hang."""
    warmup.load_compiled_step(ex.sim, file=sys.stderr)


def run_trials(ex: Experiment, requested: int, out: pathlib.Path, record: bool = False,
               formats: tuple[str, ...] = ("png",), video: bool = False) -> int:
    """Trials with learning until ``requested`` are done; outputs rewritten after each trial (and
    with ``record`` each trial's replay files, :func:`write_recording`, with ``video`` its mp4,
    :func:`write_video`); figures in ``formats``."""
    try:
        lock = lock_dir(out)  # one writer per run directory: a second run on it is refused
    except Busy as exc:
        return _fail(str(exc))
    except OSError as exc:
        return _fail(f"--out {out}: cannot create the directory ({exc.strerror})")
    try:
        return _run_locked(ex, requested, out, record, formats, video)
    finally:
        lock.release()


def _run_locked(ex: Experiment, requested: int, out: pathlib.Path, record: bool, formats: tuple[str, ...],
                video: bool = False) -> int:
    mjlog.route(out)  # MuJoCo's warnings of this run go with its files, not into the working directory
    start = len(ex.trials)
    print(f"cc-viz: trials {start + 1}-{requested} of {ex.task.name!r} ({ex.task.source}) with the "
          f"{ex.controller} controller, seed {ex.task.seed} -> {out}", file=sys.stderr)
    _load_step(ex)
    previous = signal.signal(signal.SIGTERM, raise_interrupt)
    bar = Progress(requested, "trials", initial=start)
    try:
        for i in range(start, requested):
            planned = replay.beliefs_of(ex) if record or video else None  # what it plans with, before it learns
            rec = ex.run_trial()
            write_run(ex, out, requested)
            series.save_latest(ex, out)
            if record:
                write_recording(ex, rec, i + 1, planned, out)
            if video and not write_video(ex, rec, i + 1, planned, out, bar):
                video = False  # said once; the run goes on without videos
            bar.done(f"trial {i + 1}: {rec.status}, {rec.completion_time_s:.2f} s")
    except KeyboardInterrupt:
        bar.close()
        ex.discard_trial()  # the state saved is the last completed trial's, not half of the next
        write_run(ex, out, requested, interrupted=True)
        print(f"\ncc-viz: interrupted; {len(ex.trials)} of {requested} trials saved in {out} "
              f"(continue with --resume {out})", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as exc:  # noqa: BLE001 - planning or saving failed: keep what was learned, say so
        ex.discard_trial()
        try:
            write_run(ex, out, requested)
            kept = f"{len(ex.trials)} of {requested} trials saved in {out} (continue with --resume {out})"
        except Exception as exc2:  # noqa: BLE001
            kept = f"and saving failed too ({type(exc2).__name__}: {exc2})"
        print(f"\ncc-viz: error: trial {len(ex.trials) + 1}: {type(exc).__name__}: {exc}; {kept}", file=sys.stderr)
        return EXIT_FAILED
    finally:
        signal.signal(signal.SIGTERM, previous)
    bar.close()
    write_run(ex, out, requested)  # nothing ran (already complete): still mark it so
    summary = ex.summary()
    print(trial_table(summary))
    for path in run_figures(summary, ex.records, out, formats):
        print(f"wrote {path}")
    print(f"wrote {out / 'summary.json'}, {out / 'trials.csv'} and {out / STATE_FILE}")
    return 0


def write_recording(ex: Experiment, rec, index: int, planned, out: pathlib.Path) -> list[pathlib.Path]:
    """Trial ``index``'s replay files into ``out`` (``cc_viz.viz.record``, imported only here: the
    recording draws with the app's scene code on a private viser server). A recording that fails
    is one warning line; the run and its other outputs go on."""
    try:
        from cc_viz.viz import record as record_mod

        recording = record_mod.record(replay.tape_of(ex, rec, index, *planned), ex.scene)
        return list(recording.write(out))
    except Exception as exc:  # noqa: BLE001 - a replay is an extra: it must not cost the run
        print(f"\ncc-viz: warning: trial {index}: no recording written ({type(exc).__name__}: {exc})", file=sys.stderr)
        return []


def write_video(ex: Experiment, rec, index: int, planned, out: pathlib.Path, bar: Progress) -> pathlib.Path | None:
    """Trial ``index``'s mp4 into ``out`` (``cc_viz.viz.video``, imported only here). A video that
    cannot be written is one warning line (naming what to install when OpenGL is missing); None."""
    try:
        from cc_viz.viz import video as video_mod

        path = out / video_mod.file_name(ex.task.name, index)
        return video_mod.write_video(replay.tape_of(ex, rec, index, *planned), ex.scene, path)
    except Exception as exc:  # noqa: BLE001 - a video is an extra: it must not cost the run
        bar.write(f"cc-viz: warning: trial {index}: no video written ({type(exc).__name__}: {exc})")
        return None


def run_experiment(name: str, out: pathlib.Path, seed: int | None, formats: tuple[str, ...] = ("png",),
                   paper: bool = False) -> int:
    """One of the paper's experiments (``paper``: h1/h3 in the paper's configuration); prints its
    report and writes report.txt/summary.json."""
    try:
        lock = lock_dir(out)  # as a run of trials: one writer per directory
    except Busy as exc:
        return _fail(str(exc))
    except OSError as exc:
        return _fail(f"--out {out}: cannot create the directory ({exc.strerror})")
    try:
        return _experiment_locked(name, out, seed, formats, paper)
    finally:
        lock.release()


def _experiment_locked(name: str, out: pathlib.Path, seed: int | None, formats: tuple[str, ...],
                       paper: bool = False) -> int:
    mjlog.route(out)  # MuJoCo's warnings of this run go with its files, not into the working directory
    print(f"cc-viz: experiment {name} -> {out}", file=sys.stderr)
    warmup.load_compiled_step(warmup.light_sim(), file=sys.stderr)  # a first start: announced, not compiled twice
    bars: list[Progress] = []  # made at the first trial, when the experiment has said how many

    def progress(i: int, n: int, rec) -> None:
        if not bars:
            bars.append(Progress(n, f"experiment {name}", initial=i - 1))
        bars[0].done(f"trial {i}: {rec.status}, {rec.completion_time_s:.2f} s")

    try:
        extra = {"paper": True} if paper else {}
        report = paper_mod.EXPERIMENTS[name](out, seed=seed, progress=progress, formats=formats, **extra)
    finally:
        for b in bars:
            b.close()
    print(report.text)
    write_atomic(out / "report.txt", report.text)
    write_atomic(out / "summary.json", json.dumps(report.data, indent=1))
    for path in report.figures:
        print(f"wrote {path}")
    return 0


def trial_table(summary: dict) -> str:
    """One row per trial: status, times, tracking error, jerk, and per contact force/velocity/error.

    Each column is a trials.csv column, which the last line names (lengths in cm here, m there)."""
    trials = summary["trials"]
    names = [c["name"] for c in trials[0]["contacts"]] if trials else []
    head = f"{'trial':>5} {'time s':>7} {'trans s':>7} {'timeline_error cm':>17} {'jerk':>6}"
    for n in names:
        head += f" | {n[:10]:>10}: {'F N':>5} {'v m/s':>6} {'err cm':>6}"
    rows = [head, "-" * len(head)]
    for t in trials:
        row = (f"{t['index']:>5} {t['completion_time_s']:>7.2f} {t['transition_time_s']:>7.2f} "
               f"{t['timeline_error_m'] * 100:>17.2f} {t['peak_jerk_mps3']:>6.0f}")
        for c in t["contacts"]:
            f = "-" if c["impact_force_n"] is None else f"{c['impact_force_n']:.1f}"
            e = "-" if c["prediction_error_m"] is None else f"{c['prediction_error_m'] * 100:.2f}"
            row += f" | {'detected' if c['detected'] else 'missed':>10}: {f:>5} {c['approach_velocity_mps']:>6.3f} {e:>6}"
        if t["status"] != "ok":
            row += f"  [{t['status']}]"
        rows.append(row)
    rows.append("trials.csv: time = completion_time_s, trans = transition_time_s, timeline_error_m, jerk = "
                "peak_jerk_mps3 [m/s^3]; per contact F = impact_force_n, v = approach_velocity_mps, "
                "err = prediction_error_m")
    return "\n".join(rows)


def _fail(message: str) -> int:
    print(f"cc-viz: error: {message}", file=sys.stderr)
    return EXIT_BAD_INPUT
