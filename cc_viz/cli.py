"""The command line (``cc-viz``, ``python -m cc_viz``, ``python app.py``): one flat set of options for the app
and headless runs."""

from __future__ import annotations

import os
import pathlib
import sys

from cc_viz.batch.runner import WORKER_ENV

# One BLAS thread in the command's own process too, as in a sweep's workers, set before numpy and
# scipy load (unless the user set it): every matrix here is small, and OpenBLAS's threads, left
# spinning after a large call (the region test over a whole path), take the other core from any
# other busy process (two headless runs at once: each ~40 % slower).
for _key, _value in WORKER_ENV.items():
    os.environ.setdefault(_key, _value)

from cc_viz.batch.args import Args, parse  # noqa: E402 (after the threads are set)


GENERATED_DIR = pathlib.Path("runs") / "generated"


def main(argv: list[str] | None = None) -> int:
    """Run the command line: the browser app, or with --headless/--experiment a batch run. Returns
    the exit status (the ``cc-viz`` entry point and ``python -m cc_viz`` exit with it)."""
    args = parse(argv)
    if args.warmup:
        from cc_viz.batch import warmup

        return warmup.main()
    if args.record and (not args.headless or args.experiment or args.seeds is not None or args.sweep):
        print("cc-viz: error: --record writes the replays of a --headless run of trials (not of --experiment or a "
              "sweep; in the app, use the Record and replay folder)", file=sys.stderr)
        return 2
    if args.video and (not args.headless or args.experiment or args.seeds is not None or args.sweep):
        print("cc-viz: error: --video writes the videos of a --headless run of trials (not of --experiment or a "
              "sweep)", file=sys.stderr)
        return 2
    if args.format != "png" and not (args.headless or args.experiment or args.seeds is not None or args.sweep):
        print("cc-viz: error: --format applies to the figures of --headless, --experiment and sweeps", file=sys.stderr)
        return 2
    if args.paper and args.experiment not in ("h1", "h3"):
        print("cc-viz: error: --paper runs --experiment h1 or h3 in the paper's configuration (zigzag_paper, "
              "three_contacts_paper); for a task of its own use --task zigzag_paper", file=sys.stderr)
        return 2
    if not (args.seeds is not None or args.sweep or args.write_generated is not None):
        from cc_viz.batch import warmup  # the app and a headless run: a first start's compile begins now

        warmup.begin()
    if args.write_generated is not None or args.generated is not None:
        args = generated(args)
        if args is None or isinstance(args, int):
            return args or 0
    if args.seeds is not None or args.sweep:  # (its workers load the kernels: no compile begun here)
        from cc_viz.batch import sweep_main

        return sweep_main.main(args)
    if args.headless or args.experiment:
        from cc_viz.batch import headless  # imported late: the headless path loads viser only for --record

        return headless.main(args)
    from cc_viz.viz import serve

    return serve.main(args)


def generated(args: Args) -> Args | int | None:
    """--write-generated N: write the files, None (done). --generated N: the same args with
    --task naming the written file. A conflict is an error line and status 2."""
    import dataclasses

    from cc_viz.task.families import FAMILIES, generate
    from cc_viz.task.generated import write

    seed = args.write_generated if args.write_generated is not None else args.generated
    problem = ("--generated and --write-generated exclude each other" if None not in (args.generated, args.write_generated)
               else "--generated replaces --task; give one of them" if args.generated is not None and args.task
               else "--generated does not apply to --resume (the run remembers its task)" if args.generated is not None and args.resume
               else f"the seed of a generated task must be >= 0, got {seed}" if seed < 0
               else f"--family must be one of {', '.join(FAMILIES)}, got {args.family!r}" if args.family not in FAMILIES
               else None)
    if problem:
        print(f"cc-viz: error: {problem}", file=sys.stderr)
        return 2
    gen = generate(seed, args.family)
    if args.write_generated is not None:
        path = write(gen, args.out or GENERATED_DIR)
        print(f"wrote {path} and {path.with_suffix('.xml')}")
        return None
    path = write(gen, GENERATED_DIR)
    return dataclasses.replace(args, task=str(path), generated=None)
