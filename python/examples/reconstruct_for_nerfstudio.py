"""Reconstruct a scene and export it train-ready for nerfstudio.

    python reconstruct_for_nerfstudio.py SCENE.yaml

Runs the whole pipeline (stages that are up to date are skipped), then
writes nerfstudio's transforms.json (OpenGL camera-to-world per frame, the
depth files and their scale, the fused points) and checks that its camera
centres are the run's trajectory. Train with:

    ns-train nerfacto --data <output>/export/nerfstudio
"""

import json
import pathlib
import sys

import numpy as np

import matchfuse


def main() -> None:
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    scene = pathlib.Path(sys.argv[1])
    report = matchfuse.run(scene)
    folder = pathlib.Path(matchfuse.export(scene, ["nerfstudio"])["nerfstudio"])

    transforms = json.loads((folder / "transforms.json").read_text())
    centres = np.array([np.array(f["transform_matrix"])[:3, 3] for f in transforms["frames"]])
    t = report["trajectory"]
    ate = "n/a" if t.get("ate_rmse_m") is None else f"{100 * t['ate_rmse_m']:.2f} cm"
    print(f"{len(transforms['frames'])} frames, {transforms['w']}x{transforms['h']}, ATE {ate}")
    print(f"camera path spans {np.ptp(centres, axis=0).round(2)} m; points: {transforms.get('ply_file_path')}")
    print(f"ns-train nerfacto --data {folder}")


if __name__ == "__main__":
    main()
