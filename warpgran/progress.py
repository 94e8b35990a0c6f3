"""Progress of long loops: a tqdm bar on a terminal or in a notebook, plain log lines elsewhere.

``progress_bar(total, desc=..., unit=...)`` returns an object with ``update(n)``, ``set_postfix_str(s)``
and ``close()`` (also a context manager):

* stderr is a terminal: a ``tqdm`` bar on stderr (redrawn in place with ``\\r``);
* inside a Jupyter kernel: ``tqdm.auto`` (a widget where ipywidgets is installed);
* otherwise (a log file, a pipe, CI): no bar and no ``\\r``: one ``logging`` line (logger
  ``warpgran.progress``, level INFO) at most every ``log_every`` seconds and at the end,
  "desc: n/total unit (p %), rate, ETA".

``disable=True`` gives a silent object with the same methods.
"""

from __future__ import annotations

import logging
import sys
import time

log = logging.getLogger("warpgran.progress")


def _in_notebook() -> bool:
    ip = sys.modules.get("IPython")
    if ip is None or "ipykernel" not in sys.modules:
        return False
    try:
        return ip.get_ipython() is not None and type(ip.get_ipython()).__name__ == "ZMQInteractiveShell"
    except Exception:
        return False


def _isatty(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


class _Silent:
    n = 0

    def update(self, n: int = 1) -> None:
        self.n += n

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> None:
        pass

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


class LogProgress(_Silent):
    """Progress as newline-terminated log lines (no ``\\r``), at most one every ``log_every`` s."""

    def __init__(self, total: int, *, desc: str = "", unit: str = "it", log_every: float = 10.0,
                 logger: logging.Logger | None = None):
        self.total, self.desc, self.unit, self.log_every = int(total), desc, unit, float(log_every)
        self.log = logger or log
        self.n = 0
        self.postfix = ""
        self.t0 = self._last = time.perf_counter()
        self._closed = False

    def _line(self) -> str:
        dt = max(time.perf_counter() - self.t0, 1e-9)
        rate = self.n / dt
        frac = self.n / self.total if self.total else 1.0
        eta = (self.total - self.n) / rate if rate > 0 else float("inf")
        return (f"{self.desc + ': ' if self.desc else ''}{self.n}/{self.total} {self.unit} ({100 * frac:.0f} %), "
                f"{rate:,.4g} {self.unit}/s, elapsed {dt:,.1f} s, ETA {eta:,.1f} s"
                + (f", {self.postfix}" if self.postfix else ""))

    def update(self, n: int = 1) -> None:
        self.n += n
        now = time.perf_counter()
        if now - self._last >= self.log_every and self.n < self.total:
            self._last = now
            self.log.info(self._line())

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> None:
        self.postfix = s

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self.log.info(self._line())


def progress_bar(total: int, *, desc: str = "", unit: str = "it", disable: bool = False, log_every: float = 10.0,
                 file=None):
    """A progress object for ``total`` units (see the module docstring for what it shows where)."""
    if disable:
        return _Silent()
    stream = file if file is not None else sys.stderr
    if _in_notebook():
        from tqdm.auto import tqdm

        return tqdm(total=total, desc=desc, unit=unit)
    if _isatty(stream):
        from tqdm import tqdm

        return tqdm(total=total, desc=desc, unit=unit, file=stream, dynamic_ncols=True, unit_scale=True)
    return LogProgress(total, desc=desc, unit=unit, log_every=log_every)
