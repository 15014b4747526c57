"""The sweep's command line (``--seeds``, ``--sweep``): what to run, then a grid's sweep
(:mod:`cc_viz.batch.sweep`) or a paper experiment over seeds (:mod:`cc_viz.batch.sweep_experiments`).

Its own module so that both of those stay below it (neither imports the other's caller)."""

from __future__ import annotations

import pathlib
import sys

from cc_viz.batch.sweep import Plan, SweepError, make_plan, parse_seeds, run_sweep, summary_text
from cc_viz.task.schema import TaskError

EXIT_BAD_INPUT = 2


def main(args) -> int:
    """``python app.py ... --seeds ... | --sweep ...`` (``batch.args.Args``); the exit status."""
    from cc_viz.model.scene import SceneError

    try:
        plan, seeds, out, ray_address = _what_to_run(args)
        formats = _formats(args.format)
    except (SweepError, TaskError, SceneError) as exc:
        print(f"cc-viz: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"cc-viz: error: --out {out}: cannot create the directory ({exc.strerror})", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        if plan is None:
            from cc_viz.batch.sweep_experiments import run_experiment_seeds

            print(run_experiment_seeds(args.experiment, seeds, out, args.jobs, ray_address,
                                       options={"paper": True} if args.paper else None))
        else:
            result = run_sweep(plan, out, args.jobs, ray_address, formats=formats)
            print(summary_text(result))
            print(f"wrote {out / 'sweep.json'}, {out / 'sweep.csv'} and a plot per swept key", file=sys.stderr)
    except SweepError as exc:  # e.g. --out holds another experiment's runs
        print(f"cc-viz: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"\ncc-viz: interrupted; finished runs are kept in {out} (run the same command to continue)",
              file=sys.stderr)
        return 130
    return 0


def _what_to_run(args) -> tuple[Plan | None, list[int], pathlib.Path, str | None]:
    """(the sweep's plan, or None for --experiment; seeds; out; Ray address) of the command line,
    or SweepError / TaskError naming the option."""
    from cc_viz.batch.args import DEFAULT_TRIALS
    from cc_viz.task.load import DEFAULT_TASK, load_task

    ray_address = args.ray_address or args.ray
    if args.ray_address and args.ray:
        raise SweepError("--ray local and --ray-address exclude each other; give one")
    if args.jobs is not None and args.jobs < 1:
        raise SweepError(f"--jobs must be at least 1, got {args.jobs}")
    if args.resume:
        raise SweepError("--resume does not apply to a sweep: re-run the same command to continue it")
    if args.trials is not None and args.trials < 1:
        raise SweepError(f"--trials must be at least 1, got {args.trials}")
    if ray_address is not None:
        try:
            import ray  # noqa: F401
        except ImportError:
            raise SweepError(f"--ray-address {ray_address}: Ray is not installed "
                             "(pip install -e .[ray])") from None
    if args.experiment:
        if args.sweep:
            raise SweepError("--sweep applies to --task runs; --experiment takes only --seeds")
        seeds = parse_seeds(args.seeds) if args.seeds is not None else [args.seed or 0]
        tag = "-paper" if args.paper else ""
        return None, seeds, args.out or pathlib.Path("runs") / f"{args.experiment}{tag}-seeds", ray_address
    source = args.task or DEFAULT_TASK
    task = load_task(source)
    seeds = parse_seeds(args.seeds) if args.seeds is not None else [args.seed if args.seed is not None else task.seed]
    plan = make_plan(source, task, args.controller, args.trials or DEFAULT_TRIALS, seeds, list(args.sweep))
    return plan, seeds, args.out or pathlib.Path("runs") / f"sweep-{task.name}", ray_address


def _formats(text: str) -> tuple[str, ...]:
    from cc_viz.batch.figures import parse_formats

    try:
        return parse_formats(text)
    except ValueError as exc:
        raise SweepError(str(exc)) from None


