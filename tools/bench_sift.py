"""OpenCV SIFT on the image pairs `matchfuse bench sift --list` wrote.

Writes DIR/pair_K.txt (`a x y` / `b x y` keypoints, `m i j` matches: ratio
test and mutual, as matchfuse matches) and DIR/times.txt (detect + describe
ms per image) for `matchfuse bench sift --external DIR`.

Usage: bench_sift.py PAIRS.txt DIR FEATURES RATIO CONTRAST
"""

import sys
import time

import cv2
import numpy as np


def matches(da, db, ratio):
    """A→B nearest neighbours passing the ratio test whose B→A nearest neighbour is the same (matchfuse's rule)."""
    bf = cv2.BFMatcher(cv2.NORM_L2)
    ab = bf.knnMatch(da, db, k=2)
    best_ba = {m[0].queryIdx: m[0].trainIdx for m in bf.knnMatch(db, da, k=1) if m}
    out = []
    for m in ab:
        if len(m) == 2 and m[0].distance < ratio * m[1].distance and best_ba.get(m[0].trainIdx) == m[0].queryIdx:
            out.append((m[0].queryIdx, m[0].trainIdx))
    return out


def main():
    pairs, out, features, ratio, contrast = sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4]), float(sys.argv[5])
    cv2.setNumThreads(2)
    sift = cv2.SIFT_create(nfeatures=features, contrastThreshold=contrast)
    times = []
    for k, line in enumerate(open(pairs).read().split("\n")):
        if not line.strip():
            continue
        feats = []
        for path in line.split():
            img = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
            if img is None:
                sys.exit(f"{path}: cannot read the image")
            t = time.perf_counter()
            kp, d = sift.detectAndCompute(img, None)
            times.append(1e3 * (time.perf_counter() - t))
            feats.append((kp, d if d is not None else np.zeros((0, 128), np.float32)))
        m = matches(feats[0][1], feats[1][1], ratio) if len(feats[0][0]) >= 2 and len(feats[1][0]) >= 2 else []
        with open(f"{out}/pair_{k}.txt", "w") as f:
            for tag, (kp, _) in zip("ab", feats):
                for p in kp:
                    f.write(f"{tag} {p.pt[0]:.3f} {p.pt[1]:.3f}\n")
            for i, j in m:
                f.write(f"m {i} {j}\n")
    with open(f"{out}/times.txt", "w") as f:
        f.write("\n".join(f"{t:.3f}" for t in times) + "\n")


if __name__ == "__main__":
    main()
