"""The tiled scheme (``Solver.scheme = "tiled"``, ``warpgran/kernels/tiled.py``): the same trajectory as ``fused``,
bit for bit, both on a CPU block of one thread and with cooperative CPU blocks (the tile path of a GPU)."""

import numpy as np
import pytest
import warp as wp

from warpgran import scene as sc
from warpgran.simulation import Simulation
from warpgran.solver import SolverOptions

SCENE = "warpgran/scenes/chute_small.toml"


SCENE3D = "warpgran/scenes/paper3d_h24_w16.toml"


def _run(scheme, steps, *, precision="float64", dim=2, device="cpu"):
    if dim == 2:
        over = {"scene": {"precision": precision, "seed": 3}, "box": {"length": 12.0}, "packing": {"height": 5.0},
                "gravity": {"theta": 25.0, "schedule": "constant"}}
        s = sc.load(SCENE).replace(**over)
    else:  # spheres (48 slots: a block of 64 threads per grain), softened so that they collide within the run
        over = {"scene": {"precision": precision, "seed": 1}, "box": {"length": 8.0, "width": 6.0},
                "packing": {"height": 3.0}, "material": {"youngs_modulus": 1.0e7},
                "gravity": {"theta": 25.0, "schedule": "constant"}}
        s = sc.load(SCENE3D).replace(**over)
    sim = Simulation(s, device=device, solver_options=SolverOptions(scheme=scheme))
    sim.run(steps, output_every=steps)
    return sim.numpy()


@pytest.mark.parametrize("cpu_blocks,precision,dim", [(True, "float64", 2), (True, "mixed", 2), (True, "mixed", 3),
                                                      (False, "float64", 2)],
                         ids=["cooperative_2d_float64", "cooperative_2d_mixed", "cooperative_3d_mixed",
                              "one_thread_blocks_2d_float64"])
def test_the_tiled_step_follows_the_fused_trajectory_bit_for_bit(cpu_blocks, precision, dim):
    """A falling, colliding layer on the rough base (contacts with history, rotation, glued grains, rebuilds):
    with cooperative blocks each slot's force is a thread of its own and the sums come from the tile."""
    was = wp.config.enable_cpu_blocks
    wp.config.enable_cpu_blocks = cpu_blocks
    try:
        got = _run("tiled", 600, precision=precision, dim=dim)
    finally:
        wp.config.enable_cpu_blocks = was
    ref = _run("fused", 600, precision=precision, dim=dim)
    for key in ("position", "velocity", "angular_velocity"):
        np.testing.assert_array_equal(got[key], ref[key], err_msg=key)
    assert np.abs(ref["velocity"]).max() > 0.1  # the layer moved


def test_the_tiled_block_holds_whole_warps_of_grains_slots():
    from warpgran.kernels.tiled import block_shape

    assert block_shape(16) == (2, 32) and block_shape(48) == (1, 64) and block_shape(8) == (4, 32)


def test_the_tiled_step_on_the_device_follows_the_fused_trajectory_to_round_off(device):
    """On a GPU the tile path runs in blocks of 32 (2D) or 64 (3D) threads; nvcc contracts a*b + c per kernel, so
    the two schemes may differ in the last bits there: 400 steps of the colliding layer agree to 1e-9 m."""
    for dim in (2, 3):
        got = _run("tiled", 400, precision="mixed", dim=dim, device=device)
        ref = _run("fused", 400, precision="mixed", dim=dim, device=device)
        np.testing.assert_allclose(got["position"], ref["position"], rtol=0, atol=1e-9, err_msg=f"{dim}D")
        np.testing.assert_allclose(got["velocity"], ref["velocity"], rtol=0, atol=1e-6, err_msg=f"{dim}D")
