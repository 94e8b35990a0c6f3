import os

import pytest

os.environ.setdefault("WARP_CACHE_PATH", os.path.join(os.path.expanduser("~"), ".cache", "warp-warpgran"))


# WARPGRAN_TEST_DEVICE=cuda:0 runs every device-capable test (those taking the ``device`` fixture, or marked
# ``device``) on that device only: `WARPGRAN_TEST_DEVICE=cuda:0 python -m pytest -m device -rA` is the whole
# CUDA-capable part of the suite on the card, with the name of each test that passed (benchmarks/gpu_suite.sh,
# part tests_cuda). Unset: CPU always, and cuda:0 too when present.
TEST_DEVICE = os.environ.get("WARPGRAN_TEST_DEVICE")


def pytest_configure(config):
    import warp as wp

    config.addinivalue_line("markers", "device: runs on WARPGRAN_TEST_DEVICE (the device fixture, or the env var)")
    wp.config.log_level = wp.LOG_WARNING  # no init banner or module-load lines on stdout
    wp.init()


def pytest_collection_modifyitems(config, items):
    for item in items:
        if "device" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.device)


def _devices():
    import warp as wp

    if TEST_DEVICE:
        return [TEST_DEVICE]
    devs = ["cpu"]
    if wp.is_cuda_available():
        devs.append("cuda:0")
    return devs


@pytest.fixture(params=_devices())
def device(request):
    """Tests that take this fixture run once per available device (CPU always, CUDA when present), or only on
    WARPGRAN_TEST_DEVICE when it is set."""
    return request.param


@pytest.fixture(scope="session")
def chute_small_rest(tmp_path_factory):
    """scenes/chute_small.toml sedimented once per session (``chute.prepare``, ~4 s on the CPU): test_chute.py and
    test_measure.py each sedimented this very layer (bit-identical on the CPU). Start runs from its file
    (``chute.from_prepared``); read its ``.sim``, never step it (another module reads it after you)."""
    from pathlib import Path

    from warpgran import chute
    from warpgran import scene as sc

    scene = sc.load(Path(__file__).resolve().parents[1] / "warpgran" / "scenes" / "chute_small.toml")
    return chute.prepare(scene, path=tmp_path_factory.mktemp("chute_small") / "rest.npz")
