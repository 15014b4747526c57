"""cc-viz command line: the browser app by default, --headless for batch runs."""

from __future__ import annotations

import sys


def main() -> int:
    print("cc-viz: the browser app is not built yet (see the open issues); the library is importable as cc_viz.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
