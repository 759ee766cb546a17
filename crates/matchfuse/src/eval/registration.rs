//! The geometric-registration evaluator of Choi et al. 2015 as 3DMatch used
//! it (`evaluate.m`, `mrEvaluateRegistration.m`): per scene, `gt.log`
//! (T_ij mapping fragment j into i), `gt.info` (6×6 Λ = Σ GᵀG over up to
//! 5000 ground-truth correspondences, Λ(1,1) their count) and a result
//! `.log`. Only pairs with `j − i > 1` count. For a reported pair present
//! in `gt.log`: `E = inv(T_gt)·T_est`, `ξ = [t_E ; q_xyz]` with the
//! ordinary (Hamilton) unit quaternion's vector part
//! `[R32 − R23, R13 − R31, R21 − R12] / (4 q_w)`, `rmse² = ξᵀΛξ / Λ(1,1)`,
//! success when `rmse² ≤ 0.04` (0.2 m). A 180° rotation (q_w = 0) or
//! `Λ(1,1) = 0` is a failure, never a crash. Recall = successes / ground-truth
//! pairs, precision = successes / reported pairs; the benchmark figure is the
//! mean over scenes.

use crate::error::{Error, Result};
use crate::geometry::pose::pose_from_matrix;
use crate::io::trajectory::{parse_log_lines, LogEntry};
use nalgebra::{Matrix4, Matrix6, Vector6};
use std::collections::BTreeSet;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Success threshold on rmse² (0.2 m squared).
pub const SUCCESS_RMSE2: f64 = 0.04;

/// One block of `gt.info`.
#[derive(Debug, Clone, PartialEq)]
pub struct InfoEntry {
    pub i: usize,
    pub j: usize,
    pub n: usize,
    pub info: Matrix6<f64>,
}

/// Parse `gt.info`: blocks of 7 lines, `i j n` then a 6×6 matrix.
pub fn parse_info(text: &str, path: &Path) -> Result<Vec<InfoEntry>> {
    Ok(parse_info_lines(text, path)?.into_iter().map(|(_, e)| e).collect())
}

/// [`parse_info`] with the line of each block's header.
pub fn parse_info_lines(text: &str, path: &Path) -> Result<Vec<(usize, InfoEntry)>> {
    let mut out = Vec::new();
    for b in crate::io::trajectory::parse_blocks(text, path, 6)? {
        let m = Matrix6::from_row_slice(&b.values);
        if (m - m.transpose()).abs().max() > 1e-6 * m.abs().max().max(1.0) || m[(0, 0)] < 0.0 {
            return Err(Error::input_at(
                path,
                b.line,
                "expected a symmetric information matrix with a non-negative first entry (the correspondence count)",
            ));
        }
        out.push((b.line, InfoEntry { i: b.i, j: b.j, n: b.n, info: m }));
    }
    Ok(out)
}

/// Write `gt.info` blocks.
pub fn write_info(w: &mut dyn std::io::Write, entries: &[InfoEntry]) -> std::io::Result<()> {
    for e in entries {
        writeln!(w, "{}\t{}\t{}", e.i, e.j, e.n)?;
        for r in 0..6 {
            let row: Vec<String> = (0..6).map(|c| format!("{:.8e}", e.info[(r, c)])).collect();
            writeln!(w, "{}", row.join("\t"))?;
        }
    }
    Ok(())
}

/// rmse² of an estimate against the ground truth under `info`; None when
/// undefined (a 180° error rotation, or `Λ(1,1) = 0`), which counts as a
/// failure.
pub fn rmse2(t_gt: &Matrix4<f64>, t_est: &Matrix4<f64>, info: &Matrix6<f64>) -> Option<f64> {
    let inv = t_gt.try_inverse()?;
    let e = inv * t_est;
    let tr = e[(0, 0)] + e[(1, 1)] + e[(2, 2)];
    let s = 1.0 + tr;
    // NaN fails too.
    if s.is_nan() || s <= 1e-12 {
        return None;
    }
    let qw = 0.5 * s.sqrt();
    if qw.abs() < 1e-9 {
        return None;
    }
    let q = [
        (e[(2, 1)] - e[(1, 2)]) / (4.0 * qw),
        (e[(0, 2)] - e[(2, 0)]) / (4.0 * qw),
        (e[(1, 0)] - e[(0, 1)]) / (4.0 * qw),
    ];
    let xi = Vector6::new(e[(0, 3)], e[(1, 3)], e[(2, 3)], q[0], q[1], q[2]);
    let n = info[(0, 0)];
    if n.is_nan() || n <= 0.0 {
        return None;
    }
    let p = (xi.transpose() * info * xi)[(0, 0)] / n;
    p.is_finite().then_some(p)
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct SceneScore {
    pub scene: String,
    /// Ground-truth pairs with j − i > 1.
    pub gt_pairs: usize,
    /// Reported pairs with j − i > 1.
    pub reported: usize,
    pub successes: usize,
    pub recall: f64,
    /// None when nothing was reported.
    pub precision: Option<f64>,
}

/// Score `result` against `gt` / `info`.
pub fn score(scene: &str, gt: &[LogEntry], info: &[InfoEntry], result: &[LogEntry]) -> SceneScore {
    let infos: HashMap<(usize, usize), &Matrix6<f64>> = info.iter().map(|e| ((e.i, e.j), &e.info)).collect();
    let gts: HashMap<(usize, usize), &Matrix4<f64>> =
        gt.iter().filter(|e| e.j > e.i + 1).map(|e| ((e.i, e.j), &e.matrix)).collect();
    let mut reported = 0;
    let mut successes = 0;
    for r in result.iter().filter(|e| e.j > e.i + 1) {
        reported += 1;
        if let (Some(t), Some(l)) = (gts.get(&(r.i, r.j)), infos.get(&(r.i, r.j))) {
            if rmse2(t, &r.matrix, l).is_some_and(|p| p <= SUCCESS_RMSE2) {
                successes += 1;
            }
        }
    }
    let gt_pairs = gts.len();
    SceneScore {
        scene: scene.to_string(),
        gt_pairs,
        reported,
        successes,
        recall: if gt_pairs > 0 { successes as f64 / gt_pairs as f64 } else { 0.0 },
        precision: (reported > 0).then(|| successes as f64 / reported as f64),
    }
}

fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|e| Error::io(path, e))
}

/// A scene's ground truth: `gt.log` and `gt.info`, checked to list the same
/// pairs.
#[derive(Debug, Clone)]
pub struct GroundTruth {
    pub log: Vec<LogEntry>,
    pub info: Vec<InfoEntry>,
}

/// Check a registration `.log` (ground truth or result): a header `i j n`
/// with i < j < n, one `n` throughout (equal to `fragments` when given), no
/// pair listed twice, and a rigid transform in every block.
pub fn check_pair_log(blocks: &[(usize, LogEntry)], fragments: Option<usize>, path: &Path) -> Result<()> {
    let n0 = fragments.or(blocks.first().map(|b| b.1.n));
    let mut seen = BTreeSet::new();
    for (line, e) in blocks {
        let at = |msg: String| Error::input_at(path, *line, msg);
        if Some(e.n) != n0 {
            return Err(at(format!(
                "pair {} {} says {} fragments; expected {} as {}",
                e.i,
                e.j,
                e.n,
                n0.unwrap_or(0),
                if fragments.is_some() { "in gt.log" } else { "in the first block" }
            )));
        }
        if e.i >= e.j || e.j >= e.n {
            return Err(at(format!("pair {} {} of {}: expected fragment indices i < j < n", e.i, e.j, e.n)));
        }
        if !seen.insert((e.i, e.j)) {
            return Err(at(format!("pair {} {} is listed twice", e.i, e.j)));
        }
        pose_from_matrix(&e.matrix).map_err(|m| at(format!("pair {} {}: not a rigid transform ({m})", e.i, e.j)))?;
    }
    Ok(())
}

/// Read `dir/gt.log` and `dir/gt.info` and check that they list the same
/// pairs, with fragment indices below the scene's count.
pub fn read_ground_truth(dir: &Path) -> Result<GroundTruth> {
    let (lp, ip) = (dir.join("gt.log"), dir.join("gt.info"));
    let log = parse_log_lines(&read_text(&lp)?, &lp)?;
    if log.is_empty() {
        return Err(Error::input(&lp, "expected at least one pair `i j n` with its 4x4 transform, found none"));
    }
    check_pair_log(&log, None, &lp)?;
    let info = parse_info_lines(&read_text(&ip)?, &ip)?;
    let n = log[0].1.n;
    let mut listed = BTreeSet::new();
    for (line, e) in &info {
        if e.n != n || e.i >= e.j || e.j >= n {
            return Err(Error::input_at(
                &ip,
                *line,
                format!("pair {} {} of {}: expected i < j < {n} as in gt.log", e.i, e.j, e.n),
            ));
        }
        if !listed.insert((e.i, e.j)) {
            return Err(Error::input_at(&ip, *line, format!("pair {} {} is listed twice", e.i, e.j)));
        }
    }
    let seen: BTreeSet<(usize, usize)> = log.iter().map(|(_, e)| (e.i, e.j)).collect();
    if let Some(&(i, j)) = seen.difference(&listed).next() {
        let missing = seen.difference(&listed).count();
        return Err(Error::input(
            &ip,
            format!(
                "pair {i} {j} of gt.log has no information matrix here ({missing} of {} pairs have none)",
                seen.len()
            ),
        ));
    }
    if let Some(&(i, j)) = listed.difference(&seen).next() {
        return Err(Error::input(&ip, format!("pair {i} {j} is not in gt.log")));
    }
    Ok(GroundTruth { log: log.into_iter().map(|(_, e)| e).collect(), info: info.into_iter().map(|(_, e)| e).collect() })
}

/// Score `<dir>/<name>` against `<dir>/gt.log` and `<dir>/gt.info`.
pub fn score_dir(dir: &Path, name: &str) -> Result<SceneScore> {
    let p = |f: &str| -> PathBuf { dir.join(f) };
    for f in ["gt.log", "gt.info", name] {
        if !p(f).is_file() {
            return Err(Error::input(dir, format!("expected `{f}` in the scene folder")));
        }
    }
    let gt = read_ground_truth(dir)?;
    let rp = p(name);
    let result = parse_log_lines(&read_text(&rp)?, &rp)?;
    check_pair_log(&result, Some(gt.log[0].n), &rp)?;
    let result: Vec<LogEntry> = result.into_iter().map(|(_, e)| e).collect();
    Ok(score(&scene_name(dir), &gt.log, &gt.info, &result))
}

/// The scene a ground-truth folder belongs to: the paper's folders are
/// `<scene>-evaluation`, ours `<output>/gt/fragments`.
pub fn scene_name(dir: &Path) -> String {
    let names: Vec<String> =
        dir.components().rev().take(3).map(|c| c.as_os_str().to_string_lossy().into_owned()).collect();
    match names.as_slice() {
        [f, g, out, ..] if f == "fragments" && g == "gt" => out.clone(),
        [last, ..] => last.strip_suffix("-evaluation").unwrap_or(last).to_string(),
        [] => dir.display().to_string(),
    }
}

/// Mean recall and precision over scenes (a scene that reported nothing
/// counts precision 0).
pub fn mean(scores: &[SceneScore]) -> (f64, f64) {
    let n = scores.len().max(1) as f64;
    (
        scores.iter().map(|s| s.recall).sum::<f64>() / n,
        scores.iter().map(|s| s.precision.unwrap_or(0.0)).sum::<f64>() / n,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Rotation3, Translation3, Vector3};

    fn iso(r: Rotation3<f64>, t: Vector3<f64>) -> Matrix4<f64> {
        nalgebra::Isometry3::from_parts(Translation3::from(t), r.into()).to_homogeneous()
    }

    #[test]
    fn rmse_of_a_pure_translation_is_its_length_and_180_degrees_fails() {
        let info = Matrix6::identity() * 5000.0;
        let gt = iso(Rotation3::identity(), Vector3::new(1.0, 2.0, 3.0));
        let est = iso(Rotation3::identity(), Vector3::new(1.1, 2.0, 3.0));
        assert!((rmse2(&gt, &est, &info).unwrap() - 0.01).abs() < 1e-12);
        // Small rotation: the vector part is about half the rotation vector.
        let est = gt * iso(Rotation3::from_axis_angle(&Vector3::z_axis(), 0.2), Vector3::zeros());
        let p = rmse2(&gt, &est, &info).unwrap();
        assert!((p - (0.1f64.sin()).powi(2)).abs() < 1e-9, "{p}");
        let flip = gt * iso(Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI), Vector3::zeros());
        assert_eq!(rmse2(&gt, &flip, &info), None);
        assert_eq!(rmse2(&gt, &est, &Matrix6::zeros()), None);
    }

    fn block(i: usize, j: usize, n: usize, m: &str) -> String {
        format!("{i} {j} {n}\n{m}")
    }
    const ID4: &str = "1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n";
    fn info6() -> String {
        (0..6).map(|r| (0..6).map(|c| if r == c { "10 " } else { "0 " }).collect::<String>() + "\n").collect()
    }

    /// A scene folder with pairs (0,2), (0,3), (1,3) of 4 fragments.
    fn scene(result: &str, info: Option<&str>) -> (tempfile::TempDir, Result<SceneScore>) {
        let d = tempfile::tempdir().unwrap();
        let pairs = [(0, 2), (0, 3), (1, 3)];
        let log: String = pairs.iter().map(|&(i, j)| block(i, j, 4, ID4)).collect();
        let inf: String = pairs.iter().map(|&(i, j)| block(i, j, 4, &info6())).collect();
        std::fs::write(d.path().join("gt.log"), log).unwrap();
        std::fs::write(d.path().join("gt.info"), info.map(str::to_string).unwrap_or(inf)).unwrap();
        std::fs::write(d.path().join("r.log"), result).unwrap();
        let s = score_dir(d.path(), "r.log");
        (d, s)
    }

    #[test]
    fn result_and_ground_truth_logs_are_checked() {
        let (_d, ok) = scene(&(block(0, 2, 4, ID4) + &block(1, 3, 4, ID4)), None);
        let ok = ok.unwrap();
        assert_eq!((ok.gt_pairs, ok.successes), (3, 2));
        let skew = "1 0 0 0\n0 2 0 0\n0 0 1 0\n0 0 0 1\n";
        for (result, want) in [
            (block(0, 9, 4, ID4), "r.log:1"),
            (block(3, 3, 4, ID4), "i < j < n"),
            (block(0, 2, 4, ID4) + &block(0, 2, 4, ID4), "r.log:6: pair 0 2 is listed twice"),
            (block(0, 2, 4, ID4) + &block(1, 3, 5, ID4), "says 5 fragments"),
            (block(0, 2, 4, skew), "not a rigid"),
        ] {
            let (_d, e) = scene(&result, None);
            let e = e.unwrap_err().to_string();
            assert!(e.contains(want), "{result}: {e}");
        }
        let (_d, e) = scene("", Some(""));
        assert!(e.unwrap_err().to_string().contains("gt.info: pair 0 2 of gt.log has no information matrix"));
        let (_d, e) = scene("", Some(&block(0, 2, 4, &info6())));
        assert!(e.unwrap_err().to_string().contains("2 of 3 pairs have none"));
    }
}
