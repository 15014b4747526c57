"""cc-viz command line: the browser app by default, --headless for batch runs (``--help``)."""

from __future__ import annotations

import sys

from cc_viz import cli


def main(argv: list[str] | None = None) -> int:
    args = cli.parse(argv)
    if args.headless or args.experiment:
        from cc_viz import headless

        return headless.main(args)
    from cc_viz.viz import app

    return app.main(args)


if __name__ == "__main__":
    sys.exit(main())
