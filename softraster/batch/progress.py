"""Progress of a batch on stderr: a bar on a terminal, one plain line per entry otherwise."""

from __future__ import annotations

import time


def _duration(seconds: float) -> str:
    seconds = int(round(seconds))
    if seconds < 60:
        return f"{seconds} s"
    m, s = divmod(seconds, 60)
    return f"{m} min {s:02d} s" if m < 60 else f"{m // 60} h {m % 60:02d} min"


class Progress:
    """``[#####     ] 12/40  3.1 images/s  ETA 9 s`` (a TTY) or ``[12/40] ID rendered`` lines.

    ``total`` counts the entries that will run (skipped ones are not timed). On a terminal
    the bar is redrawn at most every 0.1 s; the rate is over the whole run so far.
    """

    def __init__(self, stream, total: int, tty: bool | None = None, width: int = 30):
        self.stream, self.total, self.width = stream, total, width
        self.tty = stream.isatty() if tty is None else tty
        self.start = time.perf_counter()
        self.done = 0
        self.last = -1.0

    def line(self) -> str:
        elapsed = time.perf_counter() - self.start
        rate = self.done / elapsed if elapsed > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else None
        filled = int(self.width * self.done / max(self.total, 1))
        return (f"[{'#' * filled}{' ' * (self.width - filled)}] {self.done}/{self.total}  {rate:.2f} images/s  "
                f"ETA {_duration(eta) if eta is not None else '?'}")

    def update(self, entry_id: str, what: str) -> None:
        """One more entry finished; ``what`` says how (``rendered``, ``FAIL: ...``)."""
        self.done += 1
        if not self.tty:
            self.stream.write(f"[{self.done}/{self.total}] {entry_id} {what}\n")
            self.stream.flush()
            return
        now = time.perf_counter()
        if self.done < self.total and now - self.last < 0.1:
            return
        self.last = now
        self.stream.write("\r" + self.line())
        self.stream.flush()

    def close(self) -> None:
        if self.tty and self.last >= 0:
            self.stream.write("\n")
            self.stream.flush()
