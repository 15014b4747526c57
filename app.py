"""cc-viz command line: the browser app by default, --headless for batch runs (``--help``)."""

from __future__ import annotations

import sys

from cc_viz import cli


def main(argv: list[str] | None = None) -> int:
    args = cli.parse(argv)
    if args.write_generated is not None or args.generated is not None:
        args = generated(args)
        if args is None or isinstance(args, int):
            return args or 0
    if args.headless or args.experiment:
        from cc_viz import headless

        return headless.main(args)
    from cc_viz.viz import app

    return app.main(args)


def generated(args: cli.Args) -> cli.Args | int | None:
    """--write-generated N: write the files, None (done). --generated N: the same args with
    --task naming the written file. A conflict is an error line and status 2."""
    import dataclasses

    from cc_viz.generate import generate, write

    seed = args.write_generated if args.write_generated is not None else args.generated
    problem = ("--generated and --write-generated exclude each other" if None not in (args.generated, args.write_generated)
               else "--generated replaces --task; give one of them" if args.generated is not None and args.task
               else "--generated does not apply to --resume (the run remembers its task)" if args.generated is not None and args.resume
               else f"the seed of a generated task must be >= 0, got {seed}" if seed < 0 else None)
    if problem:
        print(f"cc-viz: error: {problem}", file=sys.stderr)
        return 2
    gen = generate(seed)
    if args.write_generated is not None:
        path = write(gen, args.out or cli.GENERATED_DIR)
        print(f"wrote {path} and {path.with_suffix('.xml')}")
        return None
    path = write(gen, cli.GENERATED_DIR)
    return dataclasses.replace(args, task=str(path), generated=None)


if __name__ == "__main__":
    sys.exit(main())
