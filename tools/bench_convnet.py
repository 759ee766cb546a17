"""PyTorch side of tools/bench_convnet.

  patches OUT N               write N random TDF-like 30^3 patches (f32 LE)
  torch WEIGHTS PATCHES B R OURS
                              load matchfuse .mfnet weights into torch
                              Conv3d layers (the 3DMatch architecture),
                              describe the patches in batches of B, R runs;
                              print JSON with the median ms/patch and the
                              largest difference to our descriptors (OURS).
"""
import json
import struct
import sys
import time

import numpy as np


def write_patches(path, n):
    rng = np.random.default_rng(5)
    g = np.stack(np.meshgrid(*[np.arange(30) - 14.5] * 3, indexing="ij"), -1)  # z, y, x
    out = np.empty((n, 30, 30, 30), np.float32)
    for i in range(n):
        nrm = rng.normal(size=3)
        nrm /= np.linalg.norm(nrm)
        d = np.abs(g[..., ::-1] @ nrm - rng.uniform(-3, 3))
        out[i] = 1.0 - np.minimum(d / 5.0, 1.0)
    out.tofile(path)


def load_mfnet(path):
    import torch

    raw = open(path, "rb").read()
    assert raw[:8] == b"MFNET001", "not a .mfnet file"
    (h,) = struct.unpack("<I", raw[8:12])
    header = json.loads(raw[12 : 12 + h])
    floats = np.frombuffer(raw[12 + h :], dtype="<f4")
    channels = header["channels"]
    # The header names the max-pools (the paper's layout: one, after conv 1).
    pools = set(header.get("pools", [1]))
    layers, cin, at = [], 1, 0
    for i, cout in enumerate(channels):
        conv = torch.nn.Conv3d(cin, cout, 3)
        nw = cout * cin * 27
        conv.weight.data = torch.from_numpy(floats[at : at + nw].reshape(cout, cin, 3, 3, 3).copy())
        at += nw
        conv.bias.data = torch.from_numpy(floats[at : at + cout].copy())
        at += cout
        layers.append(conv)
        if i + 1 < len(channels):
            layers.append(torch.nn.ReLU())
        if i in pools:
            layers.append(torch.nn.MaxPool3d(2, 2))
        cin = cout
    assert at == floats.size
    return torch.nn.Sequential(*layers).eval()


def bench(weights, patches, batch, runs, ours):
    import torch

    torch.set_num_threads(2)
    net = load_mfnet(weights)
    x = torch.from_numpy(np.fromfile(patches, dtype="<f4").reshape(-1, 1, 30, 30, 30))
    n = x.shape[0]
    times, out = [], None
    with torch.inference_mode():
        net(x[: min(batch, n)])  # warm-up
        for _ in range(runs):
            t = time.perf_counter()
            parts = [net(x[i : i + batch]) for i in range(0, n, batch)]
            times.append((time.perf_counter() - t) * 1e3 / n)
            out = torch.cat(parts).reshape(n, -1).numpy()
    mine = np.fromfile(ours, dtype="<f4").reshape(n, -1)
    print(json.dumps({"ms_per_patch_median": float(np.median(times)), "runs": times,
                      "max_abs_diff": float(np.abs(out - mine).max()),
                      "max_abs_value": float(np.abs(out).max())}))


if __name__ == "__main__":
    if sys.argv[1] == "patches":
        write_patches(sys.argv[2], int(sys.argv[3]))
    else:
        bench(sys.argv[2], sys.argv[3], int(sys.argv[4]), int(sys.argv[5]), sys.argv[6])
