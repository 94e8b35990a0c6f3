"""Set-up shared by the benchmark scripts (run as ``python benchmarks/NAME.py``, which puts this folder on the path)."""

from __future__ import annotations

import platform
import sys
import time
from pathlib import Path

import warp as wp

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

# where the sedimented paper layer goes when a benchmark prepares it (later calls on a warm machine pass --prepared)
PAPER_LAYER = "/tmp/wg_probe_prepared.npz"


def start(device: str):
    """Initialise Warp without its banner; the device and the name of the card (or CPU) for the tables."""
    wp.config.log_level = wp.LOG_WARNING
    wp.init()
    dev = wp.get_device(device)
    return dev, dev.name if dev.is_cuda else platform.processor() or platform.machine()


def paper_scene(**over):
    """scenes/paper_fig4_accel.toml (h = 96 d, 96 d long, 9328 grains) with ``Scene.replace`` overrides."""
    from warpgran import scene as sc

    return sc.load(ROOT / "warpgran" / "scenes" / "paper_fig4_accel.toml").replace(**over)


def paper_layer(device: str, prepared: str | None = None, *, precision: str = "mixed", scene=None) -> str:
    """Path of the paper layer sedimented at E = 1e8 Pa (``chute.prepare``): ``prepared`` if given, else prepared
    now into ``PAPER_LAYER`` (or ``scene`` prepared instead, e.g. a small one for a CPU check)."""
    if prepared:
        return prepared
    from warpgran import chute

    t0 = time.perf_counter()
    path = PAPER_LAYER
    if scene is None:
        scene = paper_scene(material={"youngs_modulus": 1e8}, scene={"precision": precision},
                            time={"check_every": 100000})
    else:
        path = PAPER_LAYER.replace(".npz", f"_{scene.scene.name}.npz")
    chute.prepare(scene, device=device, path=path)
    print(f"prepare: {time.perf_counter() - t0:.1f} s", flush=True)
    return path
