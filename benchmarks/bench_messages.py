"""Encode + decode of one 640x480 RGB-D frame (rgb8 + 32FC1 depth), against the floor of
moving the same bytes: a bare numpy copy of both arrays, measured in the same run.

    .venv/bin/python benchmarks/bench_messages.py [--repeat 200]

Issue 5 asks for encode + decode <= 2 ms.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from vision_rc.wire.messages import DepthImage, RgbImage


def _best_ms(fn, repeat: int) -> tuple[float, float]:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    arr = np.array(times) * 1e3
    return float(np.median(arr)), float(np.percentile(arr, 95))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=200)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (480, 640, 3), dtype=np.uint8)
    depth = (0.5 + rng.random((480, 640), dtype=np.float32)).astype(np.float32)

    def baseline() -> None:
        rgb.copy()
        depth.copy()

    def roundtrip() -> None:
        a = RgbImage.decode(RgbImage(1, rgb).encode())
        b = DepthImage.decode(DepthImage(1, depth).encode())
        assert a.pixels.shape == rgb.shape and b.depth_m.shape == depth.shape

    def encode_only() -> None:
        RgbImage(1, rgb).encode()
        DepthImage(1, depth).encode()

    roundtrip()
    base_med, base_p95 = _best_ms(baseline, args.repeat)
    enc_med, enc_p95 = _best_ms(encode_only, args.repeat)
    rt_med, rt_p95 = _best_ms(roundtrip, args.repeat)
    print(f"{'case':<30} {'median ms':>10} {'p95 ms':>8} {'x baseline':>11}")
    print(f"{'numpy copy rgb+depth (base)':<30} {base_med:>10.3f} {base_p95:>8.3f} {1.0:>11.1f}")
    print(f"{'encode rgb+depth':<30} {enc_med:>10.3f} {enc_p95:>8.3f} {enc_med / base_med:>11.1f}")
    print(f"{'encode+decode rgb+depth':<30} {rt_med:>10.3f} {rt_p95:>8.3f} "
          f"{rt_med / base_med:>11.1f}")
    print(f"limit 2 ms: {'met' if rt_med <= 2.0 else 'NOT met'} (median {rt_med:.3f} ms)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
