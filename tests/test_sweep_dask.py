"""The sweep's Dask executor (studies/sweep.py, ``run_sweep(client=...)``) when a worker is lost: two worker
processes of a ``distributed.LocalCluster``, batches of one run that each sleep a moment (a fake runner), one
worker killed (SIGKILL, its nanny told not to restart it) while it runs its second batch. Every run ends done,
no finished run is run again (the killed worker's finished batch included), and the killed worker's unfinished
batch runs again, on the other worker; the sweep's solver options travel with every task to the runner. Skipped
without dask.distributed (the ``dask`` / ``test`` extras)."""

import dataclasses
import json
import os
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

distributed = pytest.importorskip("distributed")
cloudpickle = pytest.importorskip("cloudpickle")

from warpgran.studies import sweep  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SLEEP = 0.5  # [s] each batch's run time: long enough to kill a worker in the middle of one (the kill lands ~10 ms
# after the batch starts: the killer polls every 10 ms, and the two first batches start within ~10 ms of each other)


def sleeping_runner(cases, *, device, workdir, progress=None, solver_options=None):
    """The runner contract (studies/sweep.py) with a batch that takes SLEEP s; per run it appends this worker
    process's pid to run_dir/starts.txt when it starts and to run_dir/ends.txt when it finishes, and writes the
    solver options it was given to run_dir/solver.json."""
    for c in cases:
        with open(Path(c["run_dir"]) / "starts.txt", "a") as fh:
            fh.write(f"{os.getpid()}\n")
        (Path(c["run_dir"]) / "solver.json").write_text(json.dumps(dataclasses.asdict(solver_options)))
    time.sleep(SLEEP)
    out = []
    for c in cases:
        t = np.arange(0.0, c["duration"] + 1e-9, c["every"])
        v = 0.1 * c["h"] * (1 - np.exp(-t / c["t1_nominal"]))
        with open(Path(c["run_dir"]) / "ends.txt", "a") as fh:
            fh.write(f"{os.getpid()}\n")
        out.append(dict(status="done", message="", times=t, vbar=v, n_grains=int(30 * c["h"]), steps=len(t),
                        wall_s=SLEEP, dt=1e-3, h_base=0.1, surface=0.1 + c["h"] * c["d"]))
    return out


def pids(run_dir, name) -> list[int]:
    p = Path(run_dir) / name
    return [int(x) for x in p.read_text().split()] if p.exists() else []


def test_a_worker_lost_mid_sweep_costs_only_its_unfinished_batch(tmp_path):
    from warpgran.solver import SolverOptions

    options = SolverOptions(scheme="fused", cell_list=False, use_graph=False)
    data = {"study": {"name": "lost_worker", "scene": "chute_small", "youngs_modulus": 1e7, "precision": "float64",
                      "duration": 2.0, "every": 0.1, "seeds": [1, 2]},
            "batch": {"max_scenes": 1},
            "sets": [{"group": "variable h", "h": [8, 10, 12], "d": [0.1], "theta": [22]}]}
    spec = sweep.spec_from_dict(data, base_dir=ROOT)
    out = tmp_path / "study"
    cases = sweep.expand(spec, out)
    assert len(cases) == 6  # six batches of one run: three rounds on two workers
    killed = {}

    def kill_a_busy_worker(cluster):
        """Once both workers have finished a batch, kill (SIGKILL) the first worker seen starting another."""
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            ended = [c for c in cases if pids(c["run_dir"], "ends.txt")]
            busy = [(c, pids(c["run_dir"], "starts.txt")[0]) for c in cases
                    if pids(c["run_dir"], "starts.txt") and not pids(c["run_dir"], "ends.txt")]
            if len({pids(c["run_dir"], "ends.txt")[0] for c in ended}) == 2 and busy:
                case, pid = busy[0]
                nanny = next(n for n in cluster.workers.values() if n.pid == pid)
                nanny.close_gracefully()  # its nanny does not start a new worker: the cluster is one worker short
                os.kill(pid, signal.SIGKILL)
                killed.update(pid=pid, run_id=case["run_id"],
                              finished_before=[c["run_id"] for c in ended])
                return
            time.sleep(0.01)

    # the fake runner travels to the worker processes by value (they need not import this test module)
    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    try:
        with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                      silence_logs=50) as cluster, distributed.Client(cluster) as client:
            client.wait_for_workers(2, timeout=60)
            killer = threading.Thread(target=kill_a_busy_worker, args=(cluster,), daemon=True)
            killer.start()
            index = sweep.run_sweep(spec, out=out, runner=sleeping_runner, client=client, solver_options=options)
            killer.join(timeout=5)
    finally:
        cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
    assert killed, "no worker was killed in the middle of a batch"
    assert [r["status"] for r in index["runs"]] == ["done"] * 6
    pid = killed["pid"]
    by_id = {c["run_id"]: c for c in cases}
    lost = by_id[killed["run_id"]]
    survivor = {p for c in cases for p in pids(c["run_dir"], "ends.txt")} - {pid}
    assert len(survivor) == 1  # every run that finished after the kill finished on the other worker
    # the killed worker's unfinished batch: started there, run again from the start on the other worker
    assert pids(lost["run_dir"], "starts.txt") == [pid, *survivor]
    assert pids(lost["run_dir"], "ends.txt") == [*survivor]
    # every other run ran exactly once; those finished before the kill (one of them on the killed worker)
    # were not run again
    for c in cases:
        assert len(pids(c["run_dir"], "ends.txt")) == 1, c["run_id"]
        if c is not lost:
            assert pids(c["run_dir"], "starts.txt") == pids(c["run_dir"], "ends.txt"), c["run_id"]
    assert pid in {pids(by_id[r]["run_dir"], "ends.txt")[0] for r in killed["finished_before"]}
    assert sweep.read_summary(lost["run_dir"])["status"] == "done"
    # the solver options of the sweep reached the runner in every task (the one run again included)
    for c in cases:
        assert json.loads((Path(c["run_dir"]) / "solver.json").read_text()) == dataclasses.asdict(options)
        assert sweep.read_summary(c["run_dir"])["solver"] == dataclasses.asdict(options)
