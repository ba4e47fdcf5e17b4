"""A one-line progress bar for the terminal, shared by demo, animate and replay.

On a terminal the line is redrawn in place (a carriage return) at most ``min_interval_s`` apart;
into a file or a pipe (CI logs, tests) it prints a plain line every ``log_every`` of
the way instead, so logs stay short.

>>> import io
>>> out = io.StringIO()
>>> bar = ProgressLine('render', total=4, stream=out, width=8)
>>> for i in range(1, 5):
...     bar.update(i, f'frame {i}')
>>> bar.close('done')
>>> out.getvalue().splitlines()[-1]
'render [########] 100%  done'
"""

from __future__ import annotations

import sys
import time
from typing import TextIO


class ProgressLine:
    """Progress of ``total`` units (frames, seconds of drive...) on one terminal line."""

    def __init__(
        self,
        label: str,
        total: float,
        *,
        stream: TextIO | None = None,
        width: int = 28,
        min_interval_s: float = 0.1,
        log_every: float = 0.25,
    ) -> None:
        self.label = label
        self.total = max(float(total), 1e-12)
        self.stream = stream if stream is not None else sys.stderr
        self.width = width
        self.min_interval_s = min_interval_s
        self.log_every = log_every
        self.interactive = bool(getattr(self.stream, 'isatty', lambda: False)())
        self._last_draw = -float('inf')
        self._next_log = log_every
        self._length = 0

    def _line(self, done: float, text: str) -> str:
        fraction = min(max(done / self.total, 0.0), 1.0)
        filled = round(fraction * self.width)
        bar = '#' * filled + '.' * (self.width - filled)
        return f'{self.label} [{bar}] {100 * fraction:3.0f}%  {text}'.rstrip()

    def update(self, done: float, text: str = '') -> None:
        """Show ``done`` of ``total`` with a short status ``text``."""
        fraction = done / self.total
        if self.interactive:
            now = time.monotonic()
            if now - self._last_draw < self.min_interval_s and fraction < 1.0:
                return
            self._last_draw = now
            line = self._line(done, text)
            self.stream.write('\r' + line.ljust(self._length))
            self._length = len(line)
            self.stream.flush()
        elif fraction + 1e-12 >= self._next_log and fraction < 1.0:
            while self._next_log <= fraction + 1e-12:
                self._next_log += self.log_every
            self.stream.write(self._line(done, text) + '\n')
            self.stream.flush()

    def close(self, text: str = '') -> None:
        """Finish the line at 100 % with a final ``text``."""
        line = self._line(self.total, text)
        prefix = '\r' if self.interactive else ''
        self.stream.write(prefix + line.ljust(self._length) + '\n')
        self.stream.flush()
