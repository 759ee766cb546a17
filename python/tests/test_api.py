"""The Python API against the command line on the same inputs: the same
descriptors (to 1e-6), the same transform, the same recall, the same ATE,
the same fused mesh and the same run report; input arrays read in place;
errors as the package's exceptions with the command line's messages."""

import json
import os
import pathlib
import re
import threading
import time

import numpy as np
import pytest

import matchfuse

HOTEL3 = "3dmatch-bench/3dmatch-test-2.5cm/sun3d-hotel_umd-maryland_hotel3"


def cloud(data, k):
    return data / HOTEL3 / f"cloud_bin_{k}.ply"


def test_the_package_imports_with_its_api():
    for name in matchfuse.__all__:
        assert hasattr(matchfuse, name), name
    assert re.fullmatch(r"\d+\.\d+\.\d+", matchfuse.__version__)
    assert issubclass(matchfuse.InputError, ValueError)
    assert issubclass(matchfuse.FileError, OSError)


@pytest.mark.parametrize("method", ["3dmatch", "fpfh", "spin"])
def test_describe_gives_the_command_lines_descriptors(cli, data, tmp_path, method):
    out = tmp_path / "d.npy"
    p = cli("describe", cloud(data, 24), "--descriptor", method, "--keypoints", 400, "--seed", 3, "--out", out, "--json")
    summary = json.loads(p.stdout)
    theirs = np.load(out)
    their_kp = np.load(tmp_path / "d.keypoints.npy")
    points = matchfuse.read_ply(cloud(data, 24)).vertices
    kp = matchfuse.sample_keypoints(points, 400, seed=3)
    np.testing.assert_array_equal(kp.astype(np.float64), their_kp)
    ours = matchfuse.describe(points, kp, method=method)
    assert ours.dtype == np.float32 and ours.shape == theirs.shape == (400, summary["dimension"])
    assert np.abs(ours - theirs).max() <= 1e-6
    # float64 input (Open3D's np.asarray(pcd.points)) is converted once and gives the same.
    again = matchfuse.describe(points.astype(np.float64), kp.astype(np.float64), method=method)
    assert np.abs(again - theirs).max() <= 1e-6


def test_points_are_read_in_place_when_the_layout_allows():
    rng = np.random.default_rng(1)
    p = rng.random((1000, 3), dtype=np.float32)
    address, copied = matchfuse._native._borrow_probe(p)
    assert (address, copied) == (p.ctypes.data, False)
    view = np.ascontiguousarray(rng.random((2000, 3), dtype=np.float32))[500:1500]
    assert matchfuse._native._borrow_probe(view) == (view.ctypes.data, False)
    for other in (p.astype(np.float64), np.asfortranarray(p), p[::2], p.tolist()):
        address, copied = matchfuse._native._borrow_probe(other)
        assert copied
    # describe takes the probed path: a float32 cloud in, FPFH's 33 values a keypoint out.
    kp = matchfuse.sample_keypoints(p, 10)
    assert matchfuse.describe(p, kp, method="fpfh").shape == (10, 33)


def test_register_gives_the_command_lines_transform(cli, data, tmp_path):
    log = tmp_path / "r.log"
    p = cli("register", cloud(data, 24), cloud(data, 27), "--keypoints", 1500, "--seed", 2, "--out", log)
    theirs = np.loadtxt(log, skiprows=1)
    inliers = int(re.search(r"(\d+) inliers after", p.stdout).group(1))
    t_file, r_file = matchfuse.register(cloud(data, 24), cloud(data, 27), keypoints=1500, seed=2)
    assert np.abs(t_file - theirs).max() <= 1e-6
    assert r_file["inliers"] == inliers
    assert r_file["accepted"] == ("registered" in p.stdout)
    assert set(r_file["seconds"]) == {"describe_a", "describe_b", "matching", "ransac", "verify", "total"}
    # The same clouds as arrays (these fragments have no cameras beside them).
    a, b = matchfuse.read_ply(cloud(data, 24)).vertices, matchfuse.read_ply(cloud(data, 27)).vertices
    t_arr, r_arr = matchfuse.register(a, b, keypoints=1500, seed=2)
    assert np.abs(t_arr - t_file).max() <= 1e-9 and r_arr["inliers"] == r_file["inliers"]
    # A transform that maps B into A: B's points land near A's.
    assert t_file.shape == (4, 4) and np.allclose(t_file[3], [0, 0, 0, 1])


def test_evaluate_registration_gives_the_benchmarks_recall(cli, data):
    scene = data / "registration" / "sun3d-hotel_umd-maryland_hotel3-evaluation"
    p = cli("bench", "registration", "--eval", "3dmatch.log", scene, "--json")
    theirs = json.loads(p.stdout)["scenes"][0]
    ours = matchfuse.evaluate_registration(scene / "3dmatch.log", scene)
    assert ours == theirs
    assert 0 < ours["recall"] <= 1 and ours["successes"] <= ours["gt_pairs"]
    # The same result as a dict of transforms, and the ground truth itself scores 100 %.
    rows = [line.split() for line in (scene / "3dmatch.log").read_text().splitlines() if line.strip()]
    as_dict = {
        (int(rows[k][0]), int(rows[k][1])): np.array(rows[k + 1 : k + 5], dtype=np.float64)
        for k in range(0, len(rows), 5)
    }
    assert matchfuse.evaluate_registration(as_dict, scene) == ours
    truth = matchfuse.evaluate_registration(scene / "gt.log", scene)
    assert truth["recall"] == 1.0 and truth["precision"] == 1.0


def quat_xyzw(r):
    """A rotation matrix's unit quaternion (x, y, z, w), w ≥ 0."""
    m = r
    w = np.sqrt(max(0.0, 1 + m[0, 0] + m[1, 1] + m[2, 2])) / 2
    x = np.copysign(np.sqrt(max(0.0, 1 + m[0, 0] - m[1, 1] - m[2, 2])) / 2, m[2, 1] - m[1, 2])
    y = np.copysign(np.sqrt(max(0.0, 1 - m[0, 0] + m[1, 1] - m[2, 2])) / 2, m[0, 2] - m[2, 0])
    z = np.copysign(np.sqrt(max(0.0, 1 - m[0, 0] - m[1, 1] + m[2, 2])) / 2, m[1, 0] - m[0, 1])
    q = np.array([x, y, z, w])
    return q / np.linalg.norm(q)


def rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def trajectory(n, rng, noise=0.0):
    poses = np.tile(np.eye(4), (n, 1, 1))
    for k in range(n):
        poses[k, :3, :3] = rot_z(0.02 * k)
        poses[k, :3, 3] = [np.cos(0.05 * k), np.sin(0.05 * k), 0.01 * k] + noise * rng.standard_normal(3)
    return poses


def tum_text(stamps, poses):
    rows = []
    for t, p in zip(stamps, poses):
        q = quat_xyzw(p[:3, :3])
        rows.append(" ".join(f"{v:.9f}" for v in [t, *p[:3, 3], *q]))
    return "\n".join(rows) + "\n"


def test_ate_gives_the_command_lines_figures(cli, tmp_path):
    rng = np.random.default_rng(7)
    ref = trajectory(120, rng)
    est = trajectory(120, rng, noise=0.01)
    # The estimate in another frame: ATE aligns it rigidly first.
    g = np.eye(4)
    g[:3, :3], g[:3, 3] = rot_z(0.7), [0.3, -1.0, 0.2]
    est = g @ est
    stamps = 0.1 * np.arange(120)
    (tmp_path / "est.txt").write_text(tum_text(stamps + 0.005, est))
    (tmp_path / "ref.txt").write_text(tum_text(stamps, ref))
    theirs = json.loads(cli("ate", tmp_path / "est.txt", tmp_path / "ref.txt", "--json").stdout)
    ours = matchfuse.ate(tmp_path / "est.txt", tmp_path / "ref.txt")
    assert ours.keys() == theirs.keys()
    assert ours["matched"] == theirs["matched"] == 120
    for k in ("rmse", "mean", "median", "max"):
        assert abs(ours["ate_m"][k] - theirs["ate_m"][k]) <= 1e-12
    # Arrays (index as timestamp) give the same errors as the files, to the files' 9 digits.
    arrays = matchfuse.ate(est, ref)
    assert abs(arrays["ate_m"]["rmse"] - theirs["ate_m"]["rmse"]) <= 1e-6
    # 1 cm of noise per axis: an RMSE near √3 cm.
    assert 0.012 < arrays["ate_m"]["rmse"] < 0.022
    same = matchfuse.ate((stamps, ref), (stamps, ref))
    assert same["ate_m"]["rmse"] < 1e-9


def test_fuse_gives_the_command_lines_mesh(cli, data, tmp_path):
    folder = data / "realsense-tote-50"
    out = tmp_path / "m.ply"
    theirs_json = json.loads(cli("fuse", folder, "--out", out, "--json").stdout)
    theirs = matchfuse.read_ply(out)
    ds = matchfuse.read_dataset(folder)
    frames = [ds[i] for i in range(len(ds))]
    mesh, points = matchfuse.fuse(
        [f.depth for f in frames], [f.colour for f in frames], ds.poses(), ds.intrinsics
    )
    assert len(mesh.vertices) == theirs_json["vertices"] and len(mesh.faces) == theirs_json["triangles"]
    assert np.abs(mesh.vertices - theirs.vertices).max() <= 1e-6
    np.testing.assert_array_equal(mesh.faces, theirs.faces)
    np.testing.assert_array_equal(mesh.colours, theirs.colours)
    assert points.ndim == 2 and points.shape[1] == 3 and len(points) > 1000
    # Depth in millimetres (uint16) with the default scale gives the same mesh.
    mm = [np.round(f.depth * 1000).astype(np.uint16) for f in frames]
    mesh_mm, _ = matchfuse.fuse(np.stack(mm), np.stack([f.colour for f in frames]), ds.poses(), ds.K)
    assert abs(len(mesh_mm.vertices) - len(mesh.vertices)) <= 0.01 * len(mesh.vertices)


def test_read_dataset_is_what_info_prints(cli, data):
    folder = data / "realsense-tote-50"
    theirs = json.loads(cli("info", folder, "--json").stdout)
    ds = matchfuse.read_dataset(folder)
    ours = ds.summary()
    for key in ("layout", "frames", "width", "height", "intrinsics", "has_poses", "has_color"):
        assert ours[key] == theirs[key], key
    f = ds[-1]
    assert f.depth.shape == (ds.intrinsics["height"], ds.intrinsics["width"]) and f.depth.dtype == np.float32
    assert f.colour.shape == f.depth.shape + (3,) and f.colour.dtype == np.uint8
    np.testing.assert_allclose(f.pose, ds.poses()[-1])
    assert [g.name for g in ds] == ds.names
    with pytest.raises(IndexError):
        ds[len(ds)]


def test_ply_round_trip(tmp_path):
    rng = np.random.default_rng(3)
    v = rng.random((50, 3), dtype=np.float32)
    f = rng.integers(0, 50, (20, 3))
    c = rng.integers(0, 256, (50, 3), dtype=np.uint8)
    for ascii in (False, True):
        path = tmp_path / f"m{ascii}.ply"
        matchfuse.write_ply(path, matchfuse.Mesh(v, f, c), ascii=ascii)
        m = matchfuse.read_ply(path)
        np.testing.assert_allclose(m.vertices, v, atol=1e-6)
        np.testing.assert_array_equal(m.faces, f)
        np.testing.assert_array_equal(m.colours, c)
        assert m.normals is None


def test_errors_carry_the_command_lines_messages(cli, tmp_path):
    bad = tmp_path / "bad.ply"
    bad.write_text("ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nend_header\n1\n")
    p = cli("ply-info", bad, check=False)
    assert p.returncode == 2
    with pytest.raises(matchfuse.InputError) as e:
        matchfuse.read_ply(bad)
    assert str(e.value) == p.stderr.strip().removeprefix("error: ")
    with pytest.raises(matchfuse.FileError, match="nothing-here.ply"):
        matchfuse.read_ply(tmp_path / "nothing-here.ply")
    with pytest.raises(matchfuse.InputError, match=r"points: expected an \(N, 3\) array"):
        matchfuse.describe(np.zeros((10, 2), np.float32), np.zeros((1, 3), np.float32))
    with pytest.raises(matchfuse.InputError, match="non-finite"):
        matchfuse.describe(np.full((10, 3), np.nan, np.float32), np.zeros((1, 3), np.float32))
    with pytest.raises(matchfuse.InputError, match='method "sift"'):
        matchfuse.describe(np.zeros((10, 3), np.float32), np.zeros((1, 3), np.float32), method="sift")
    with pytest.raises(matchfuse.InputError, match="not a rigid transform"):
        matchfuse.ate(np.ones((5, 4, 4)), np.ones((5, 4, 4)))
    with pytest.raises(matchfuse.InputError, match="no such folder"):
        matchfuse.read_dataset(tmp_path / "none")
    scene = tmp_path / "s.yaml"
    scene.write_text("name: x\nsource: {synthetic: {frames: 0}}\noutput: out\n")
    p = cli("run", scene, check=False)
    assert p.returncode == 2
    with pytest.raises(matchfuse.InputError) as e:
        matchfuse.run(scene)
    assert str(e.value) == p.stderr.strip().removeprefix("error: ")


def test_the_gil_is_released_while_describing(data):
    points = matchfuse.read_ply(cloud(data, 24)).vertices
    kp = matchfuse.sample_keypoints(points, 1500)
    ticks = []
    stop = threading.Event()

    def count():
        while not stop.is_set():
            ticks.append(time.perf_counter())
            time.sleep(0.001)

    t = threading.Thread(target=count)
    t.start()
    t0 = time.perf_counter()
    matchfuse.describe(points, kp)
    t1 = time.perf_counter()
    stop.set()
    t.join()
    during = [x for x in ticks if t0 < x < t1]
    # A thread that needs the GIL keeps ticking while the call works.
    assert len(during) >= 0.2 * (t1 - t0) / 0.001, (len(during), t1 - t0)


SCENE = """name: py
source:
  synthetic:
    seed: 44
    frames: 40
    noise: kinect
    camera: {width: 320, height: 240, fx: 262.5, fy: 262.5, cx: 159.5, cy: 119.5}
    trajectory: {loops: 0.07}
output: out
overrides:
  fragment: {frames: 20}
  features: {keypoints: 1500}
  colour: {keyframe_every: 5}
"""


def figures(report):
    """The report's measured figures: everything but times, memory and paths."""
    if isinstance(report, dict):
        return {
            k: figures(v)
            for k, v in report.items()
            if not any(w in k for w in ("seconds", "_s", "time", "ms", "per_second", "peak_rss", "path", "file", "created"))
        }
    if isinstance(report, list):
        return [figures(v) for v in report]
    return report


def test_run_gives_the_command_lines_report(cli, tmp_path):
    for side in ("cli", "py"):
        (tmp_path / side).mkdir()
        (tmp_path / side / "s.yaml").write_text(SCENE)
    cli("run", "s.yaml", cwd=tmp_path / "cli")
    theirs = json.loads((tmp_path / "cli" / "out" / "report.json").read_text())
    cwd = os.getcwd()
    try:
        os.chdir(tmp_path / "py")
        ours = matchfuse.run("s.yaml")
    finally:
        os.chdir(cwd)
    assert ours == json.loads((tmp_path / "py" / "out" / "report.json").read_text())
    assert figures(ours) == figures(theirs)
    assert ours["trajectory"]["ate_rmse_m"] < 0.02
    written = matchfuse.export(tmp_path / "py" / "s.yaml", ["nerfstudio"])
    assert (tmp_path / "py" / "out" / "export" / "nerfstudio" / "transforms.json").is_file()
    assert set(written) == {"nerfstudio"}


def test_the_examples_run(data, tmp_path):
    import subprocess
    import sys

    examples = pathlib.Path(__file__).resolve().parents[1] / "examples"
    out = tmp_path / "overlay.ply"
    p = subprocess.run(
        [sys.executable, examples / "register_overlay.py", cloud(data, 24), cloud(data, 27), out, "--keypoints", "1000"],
        capture_output=True, text=True,
    )
    assert p.returncode == 0, p.stderr
    m = matchfuse.read_ply(out)
    n_a = len(matchfuse.read_ply(cloud(data, 24)).vertices)
    assert (m.colours[:n_a] == [255, 140, 0]).all() and (m.colours[n_a:] == [30, 110, 255]).all()
    (tmp_path / "s.yaml").write_text(SCENE)
    p = subprocess.run(
        [sys.executable, examples / "reconstruct_for_nerfstudio.py", "s.yaml"], cwd=tmp_path, capture_output=True, text=True
    )
    assert p.returncode == 0, p.stderr
    assert "ns-train nerfacto --data" in p.stdout and (tmp_path / "out/export/nerfstudio/transforms.json").is_file()
