"""Grasp-network benchmark: CPU inference time of the shipped weights on one core."""

from __future__ import annotations

import time

import numpy as np


def _median_ms(fn, repeats: int, clock=time.process_time) -> float:
    """Median ms of ``fn`` by ``clock`` (process CPU time by default: on a shared machine
    the wall time also counts other processes' turns)."""
    fn()  # warm-up (allocations, anchor cache)
    times = []
    for _ in range(repeats):
        t0 = clock()
        fn()
        times.append(clock() - t0)
    return 1000.0 * float(np.median(times))


def bench_network_inference(repeats: int = 20) -> dict:
    """Median CPU ms (1 torch thread; also the wall ms) of the shipped detector's forward
    pass + grasp selection on a 224 x 224 input and at its own input size, and of
    ``GraspNet.predict`` on a 640 x 480 RG-D image (label-free crop included); weights MB."""
    import torch

    from perception.network import GraspNet
    from perception.network.fcgn import to_tensor
    from station.sim.paths import DEFAULT_WEIGHTS

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        net = GraspNet.load_weights(DEFAULT_WEIGHTS)
        rng = np.random.default_rng(0)
        out: dict[str, float] = {"weights_mb": DEFAULT_WEIGHTS.stat().st_size / 2**20,
                                 "input_size": float(net.config.input_size)}
        for size in (224, net.config.input_size):
            x = to_tensor(rng.integers(0, 255, (1, size, size, 3), dtype=np.uint8))
            out[f"detect_ms_{size}px"] = _median_ms(lambda x=x: net.model.detect(x), repeats)
            out[f"detect_wall_ms_{size}px"] = _median_ms(lambda x=x: net.model.detect(x),
                                                         repeats, time.perf_counter)
        rgb = rng.integers(0, 255, (480, 640, 3), dtype=np.uint8)
        depth = np.full((480, 640), 0.8, np.float32)
        depth[200:280, 280:360] = 0.75
        out["predict_ms_640x480"] = _median_ms(lambda: net.predict(rgb, depth), repeats)
    finally:
        torch.set_num_threads(threads)
    return out
