"""``python -m cc_viz``: the same command line as ``cc-viz`` and ``python app.py``."""

import sys

from cc_viz.cli import main

if __name__ == "__main__":
    sys.exit(main())
