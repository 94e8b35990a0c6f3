"""Where the time of a small system's step goes (diagnostic, not a test): the paper's 96 d layer
(~9.3k grains, sedimented by ``chute.prepare`` at E = 1e8 Pa), components timed one by one.

    python benchmarks/latency_probe.py --device cuda:0 [--prepared FILE.npz]
    python benchmarks/latency_probe.py --scene chute_small --small 4   # a quick CPU check of the script

Rows: one velocity-Verlet step of each kernel scheme (``Solver.scheme``) in a graph of 256, and its kernels; one
neighbour rebuild (grid points, HashGrid.build, build_neighbors, copy_neighbors) in a graph of 64, and its parts; a
host read-back of the two-integer flag; ``Solver.step`` with the segment length held fixed at 4 ... 1024 steps, for
each scheme of ``--schemes``.
"""

from __future__ import annotations

import argparse
import datetime
import json
import time

import warp as wp

from common import paper_layer, paper_scene, start


def graph_time(dev, body, reps: int, launches: int = 5) -> float:
    """Seconds per ``body()`` call, from a graph of ``reps`` calls launched ``launches`` times."""
    with wp.ScopedCapture(device=dev) as cap:
        for _ in range(reps):
            body()
    wp.capture_launch(cap.graph)
    wp.synchronize_device(dev)
    t0 = time.perf_counter()
    for _ in range(launches):
        wp.capture_launch(cap.graph)
    wp.synchronize_device(dev)
    return (time.perf_counter() - t0) / (reps * launches)


def host_time(dev, fn, reps: int) -> float:
    fn()
    wp.synchronize_device(dev)
    t0 = time.perf_counter()
    for _ in range(reps):
        fn()
    wp.synchronize_device(dev)
    return (time.perf_counter() - t0) / reps


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--device", default="cpu")
    p.add_argument("--prepared", help="a chute.prepare npz of paper_fig4_accel at E = 1e8 (default: prepare one)")
    p.add_argument("--precision", default="mixed")
    p.add_argument("--json", help="write the rows (name, us) with the card, date and size here")
    p.add_argument("--scene", help="another scene (file or packaged name) instead of the paper layer, e.g. chute_small")
    p.add_argument("--schemes", default="per_contact,per_contact:cells,fused,two_pass,tiled",
                   help="schemes of the Solver.step rows (NAME, or NAME:cells for the cell list)")
    p.add_argument("--small", type=int, help="calls per graph of the kernel rows (default 256 on a GPU, 16 on a CPU)")
    a = p.parse_args(argv)
    dev, card = start(a.device)
    from warpgran import chute

    over = dict(material={"youngs_modulus": 1e8}, scene={"precision": a.precision}, time={"check_every": 100000})
    if a.scene:
        from warpgran import scene as sc

        scene = sc.load(a.scene).replace(**over)
    else:
        scene = paper_scene(**over)
    path = paper_layer(a.device, a.prepared, precision=a.precision, scene=scene if a.scene else None)
    sim = chute.from_prepared(path, chute.rest_scene(scene), device=a.device)
    sol, st, ct, md = sim.solver, sim.state, sim.control, sim.model
    k, nl = sol.k, sol.neighbors
    rows = []

    def add(name, sec):
        rows.append((name, sec * 1e6))
        print(f"{name:<44} {sec * 1e6:10.2f} us", flush=True)

    small = a.small or (256 if dev.is_cuda else 16)
    add("step (drift + force_kick), graph", graph_time(dev, lambda: sol._step_once(st, ct, 1), small))
    add("drift kernel, graph", graph_time(dev, lambda: sol._drift(st, ct, 1), small))
    add("force_kick kernel, graph", graph_time(dev, lambda: sol._force_kick(st, ct, sol.step_params), small))
    own = (st.position, st.position_lo, st.velocity_half, st.angular_velocity_half)
    pong = tuple(wp.clone(a) for a in own)

    def fused_pair():
        sol._fused(st, ct, own, pong, 2)
        sol._fused(st, ct, pong, own, 3)

    add("step_fused kernel (force_kick + next drift), graph", graph_time(dev, fused_pair, small // 2) / 2)
    sf, stq = sol.slots()  # allocated here, outside the graphs
    add("per_contact step (contact_forces + kick_drift), graph",
        graph_time(dev, lambda: sol._per_contact(st, ct, 2), small))
    flags = k.fill(k.Flags, rebuild=sol.rebuild_flag, status=sol.status, step=st.step)
    add("contact_forces kernel, graph", graph_time(dev, lambda: wp.launch(
        k.contact_forces, (md.max_neighbors, md.n),
        inputs=[sol.grains(st), sol.lists(st), sol.step_params, sol.contact_params, sf, stq, flags],
        device=md.device), small))
    add("rebuild (4 launches + HashGrid.build), graph", graph_time(dev, lambda: sol.rebuild(st), small // 4))
    add("HashGrid.build, graph", graph_time(dev, lambda: nl.grid.build(nl.points, nl.cell), small // 4))
    cells_ok = True
    try:
        sol.cell_list = True
        add("rebuild with the cell list (Solver.cell_list), graph", graph_time(dev, lambda: sol.rebuild(st), small // 4))
        add("cell list binning (zero, bin, scan, fill), graph", graph_time(dev, nl.bin_cells, small // 4))
    except Exception as e:  # noqa: BLE001 - report and go on with the other rows
        cells_ok = False
        print(f"cell list failed on {card}: {type(e).__name__}: {e}", flush=True)
    sol.cell_list = None
    add("HashGrid.build, host call", host_time(dev, lambda: nl.grid.build(nl.points, nl.cell), 50))
    add("rebuild, host calls", host_time(dev, lambda: sol.rebuild(st), 50))
    add("flag read-back (.numpy())", host_time(dev, lambda: sol.rebuild_flag.numpy(), 200))
    backup = st.clone()
    add("state copy (undo backup), host calls", host_time(dev, lambda: backup.assign(st), 50))
    schemes = [s.split(":") for s in a.schemes.split(",")]  # NAME or NAME:cells
    for scheme, cells in ((s[0], len(s) > 1 and s[1] == "cells") for s in schemes):
        if cells and not cells_ok:
            continue
        sol.scheme = scheme
        sol.cell_list = cells
        for seg in (4, 16, 64, 256, 1024):
            sol.segment = sol.max_segment = seg
            n = max(4096, 4 * seg) if dev.is_cuda else max(256, seg)
            sol.step(st, ct, n)  # capture
            add(f"Solver.step per step, segment {seg}, {scheme}{', cell list' if cells else ''}",
                host_time(dev, lambda: sol.step(st, ct, n), 3) / n)
    print(f"\n{card}, {datetime.date.today().isoformat()}, warp {wp.__version__}, {md.n} grains, {a.precision}")
    for name, us in rows:
        print(f"{name:<44} {us:10.2f} us")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"device": card, "date": datetime.date.today().isoformat(), "warp": wp.__version__,
                       "grains": md.n, "precision": a.precision,
                       "rows": [{"name": name, "us": us} for name, us in rows]}, fh, indent=1)


if __name__ == "__main__":
    main()
