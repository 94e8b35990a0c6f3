"""The parts of ``warpgran.kernels`` and ``warpgran.measure_kernels`` are split into builders by concern; each
kernel and func keeps the Warp key it had when the part was one ``build`` (so the generated code, the module hash
and the cached binaries are those of before the split)."""

import warp as wp

from warpgran import measure_kernels
from warpgran.kernels import Features, build_kernels


def _warp_objects(ns):
    return {name: obj for name, obj in vars(ns).items()
            if isinstance(obj, (wp.Kernel, wp._src.context.Function)) and name not in ("kernel", "func")}


def test_every_kernel_and_func_is_keyed_as_written_in_build():
    for features in (Features(), Features(dim=3, precision="mixed", batched=True)):
        for ns in (build_kernels(features), measure_kernels.build(features)):
            objects = _warp_objects(ns)
            assert objects
            for name, obj in objects.items():
                assert obj.key == f"build__locals__{name}", (name, obj.key)


def test_measurement_kernels_are_in_their_own_module():
    features = Features(dim=3)
    step, measure = build_kernels(features), measure_kernels.build(features)
    assert step.drift.module.name.startswith("warpgran.kernels.")
    assert measure.contact_stress.module.name.startswith("warpgran.measure.")
    assert set(vars(measure)) == {"grain_slabs", "contact_slabs", "top_of_grains", "fold_sample", "contact_stress"}
