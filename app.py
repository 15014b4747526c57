"""cc-viz command line: the browser app by default, --headless for batch runs (``--help``).

A thin entry for a checkout; an installed package has the same as ``cc-viz`` and ``python -m cc_viz``.
"""

from __future__ import annotations

import sys

from cc_viz.cli import main

if __name__ == "__main__":
    sys.exit(main())
