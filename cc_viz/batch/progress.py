"""Progress of long work (trials, experiments, sweeps, benchmarks) with elapsed time and ETA.

On a terminal it is one tqdm bar that redraws in place; otherwise (a log file, CI, a pipe) one
plain line per finished item, ``[3/10] text (elapsed 0:12, eta 0:28)``, so logs stay readable
and hold no carriage returns.
"""

from __future__ import annotations

import sys
import time

from tqdm import tqdm


class Progress:
    """Counts finished items of ``total``; ``done(text)`` after each one.

    Args:
        total: items to finish in all.
        desc: what is counted, before the bar ("trials").
        initial: items already finished (a resumed run); the ETA counts only those done here.
        file: where to write (default stderr); a bar only if it is a terminal.
    """

    def __init__(self, total: int, desc: str, initial: int = 0, file=None):
        self.file = file if file is not None else sys.stderr
        self.total, self.count, self._start_count = total, initial, initial
        self._t0 = time.monotonic()
        tty = bool(getattr(self.file, "isatty", lambda: False)())
        self._bar = tqdm(total=total, initial=initial, desc=desc, file=self.file, dynamic_ncols=True,
                         bar_format="{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} "
                                    "[{elapsed}<{remaining}] {postfix}") if tty else None

    def done(self, text: str = "") -> None:
        """One more item finished; ``text`` says how it went."""
        self.count += 1
        if self._bar is not None:
            self._bar.set_postfix_str(text, refresh=False)
            self._bar.update(1)
            return
        elapsed = time.monotonic() - self._t0
        here = self.count - self._start_count
        eta = elapsed / here * (self.total - self.count) if here else 0.0
        print(f"[{self.count}/{self.total}] {text} (elapsed {tqdm.format_interval(elapsed)}, "
              f"eta {tqdm.format_interval(eta)})", file=self.file, flush=True)

    def write(self, line: str) -> None:
        """A line of its own (a warning) that does not break the bar."""
        if self._bar is not None:
            self._bar.write(line, file=self.file)
        else:
            print(line, file=self.file, flush=True)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
