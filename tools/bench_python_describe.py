#!/usr/bin/env python3
"""What describing costs from Python over the Rust call, on the same cloud
and keypoints: `matchfuse describe CLOUD --repeat R --json` times the
library's describe call inside the command line (its median), and
`matchfuse.describe` is timed around the whole Python call (argument
conversion, releasing the GIL, the output array). Rounds alternate the two
so that the shared machine's load falls on both alike.

    target/venv-python/bin/python tools/bench_python_describe.py CLOUD.ply [CLOUD.ply …]
        [--keypoints 5000] [--repeat 5] [--rounds 3] [--method 3dmatch] [--bin target/release/matchfuse]

Prints one line per cloud (medians over rounds) and the overhead ratio.
"""

import argparse
import json
import os
import platform
import statistics
import subprocess
import tempfile
import time

import numpy as np

import matchfuse


def rust_median(exe, cloud, method, keypoints, repeat, out):
    p = subprocess.run(
        [exe, "describe", cloud, "--descriptor", method, "--keypoints", str(keypoints), "--repeat", str(repeat),
         "--out", out, "--json"],
        capture_output=True, text=True, check=True, env=dict(os.environ, MATCHFUSE_NO_PROGRESS="1"),
    )
    return json.loads(p.stdout)["describe_seconds_median"]


def python_median(points, kp, method, repeat):
    matchfuse.describe(points, kp, method=method)  # the network is loaded once per process, like the command's
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        matchfuse.describe(points, kp, method=method)
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("clouds", nargs="+")
    ap.add_argument("--keypoints", type=int, default=5000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--method", default="3dmatch")
    ap.add_argument("--bin", default=os.path.join(os.path.dirname(__file__), "..", "target", "release", "matchfuse"))
    a = ap.parse_args()
    print(f"# {platform.processor() or platform.machine()}, {os.cpu_count()} cores, {a.method}, "
          f"{a.keypoints} keypoints, median of {a.repeat} calls per round, {a.rounds} rounds")
    ratios = []
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "d.npy")
        for cloud in a.clouds:
            rust, py = [], []
            for _ in range(a.rounds):
                rust.append(rust_median(a.bin, cloud, a.method, a.keypoints, a.repeat, out))
                points = matchfuse.read_ply(cloud).vertices
                kp = np.load(out.replace(".npy", ".keypoints.npy"))
                ours = matchfuse.describe(points, kp, method=a.method)
                assert np.abs(ours - np.load(out)).max() <= 1e-6, "not the same descriptors"
                py.append(python_median(points, kp, a.method, a.repeat))
            r, p = statistics.median(rust), statistics.median(py)
            ratios.append(p / r)
            print(f"{os.path.basename(cloud)}: {len(points)} points; Rust {r:.3f} s, Python {p:.3f} s, "
                  f"Python/Rust {p / r:.3f} (rounds: Rust {[round(x, 3) for x in rust]}, Python {[round(x, 3) for x in py]})")
    print(f"overhead: median ratio {statistics.median(ratios):.3f}")


if __name__ == "__main__":
    main()
