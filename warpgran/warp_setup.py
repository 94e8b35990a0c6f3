"""Warp's start-up, quietly: no banner on stdout, no CUDA warning on a machine without a CUDA driver.

Warp prints a banner when it initialises (``wp.config.log_level`` at ``LOG_INFO``, its default;
``wp.config.quiet`` of older Warp versions) and, from its native library, "Warp CUDA warning: Could
not find or load the NVIDIA CUDA driver" on stderr on a CPU-only machine. :func:`init` sets the log
level to warnings and, where no CUDA driver library can be loaded (so that the warning says nothing
the user needs), initialises Warp with the stderr file descriptor pointed at /dev/null for that call
only. Where a driver is present nothing is hidden. Modules that make device arrays call it at import
(``warpgran.build``); a user who initialised Warp before keeps what they chose.
"""

from __future__ import annotations

import ctypes
import os
import sys

_done = False


def cuda_driver_loadable() -> bool:
    """Whether the CUDA driver library (libcuda / nvcuda.dll) can be loaded here."""
    names = ("nvcuda.dll",) if sys.platform == "win32" else ("libcuda.so", "libcuda.so.1")
    for name in names:
        try:
            ctypes.CDLL(name)
            return True
        except OSError:
            continue
    return False


def init() -> None:
    """Initialise Warp without its banner (and without the CUDA warning where there is no driver)."""
    global _done
    if _done:
        return
    import warp as wp

    _done = True
    try:
        from warp._src import context as _ctx
    except ImportError:  # older layout
        from warp import context as _ctx
    if getattr(_ctx, "runtime", None) is not None:  # initialised already: leave the user's settings
        return
    wp.config.log_level = wp.LOG_WARNING
    if hasattr(wp.config, "quiet"):  # Warp < 1.10
        wp.config.quiet = True
    if cuda_driver_loadable():
        wp.init()
        return
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):  # no usable fd 2 (some embedded interpreters)
        wp.init()
        return
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 2)
        os.close(devnull)
        wp.init()
    finally:
        os.dup2(saved, 2)
        os.close(saved)
