"""Which operations can sit inside a wp.capture_if body on this CUDA driver? (diagnostic)"""
import warp as wp
wp.config.log_level = wp.LOG_WARNING  # no init banner or module-load lines on stdout
wp.init()
dev = "cuda:0"


@wp.kernel
def inc(a: wp.array(dtype=wp.int32)):
    a[0] = a[0] + 1


@wp.kernel
def setflag(a: wp.array(dtype=wp.int32), v: int):
    a[0] = v


flag = wp.ones(1, dtype=wp.int32, device=dev)
cnt = wp.zeros(1, dtype=wp.int32, device=dev)
pts = wp.array([[0.1 * i, 0.2, 0.3] for i in range(1000)], dtype=wp.vec3, device=dev)
grid = wp.HashGrid(16, 16, 16, device=dev)
grid.reserve(1000)
grid.build(pts, 0.5)
bodies = {
    "kernel": lambda: wp.launch(inc, 1, inputs=[cnt], device=dev),
    "zero_": lambda: cnt.zero_(),
    "kernel_set_flag": lambda: wp.launch(setflag, 1, inputs=[flag, 1], device=dev),
    "grid.build": lambda: grid.build(pts, 0.5),
}
for name, body in bodies.items():
    try:
        with wp.ScopedCapture(device=dev) as cap:
            wp.capture_if(flag, on_true=body)
        wp.capture_launch(cap.graph)
        wp.synchronize_device(dev)
        print(f"{name:<16} ok")
    except Exception as e:
        print(f"{name:<16} FAIL {type(e).__name__}: {str(e)[:120]}")
