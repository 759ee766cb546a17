//! `matchfuse bench sift`: colour-feature matching on image pairs with
//! known geometry (a scene with depth and poses, e.g. a synthetic one).
//! For frames (i, i + gap), a match is correct when the first keypoint,
//! lifted with the first frame's depth and moved by the true relative pose,
//! projects within `tolerance_px` of the second. Precision = correct /
//! matches; recall = correct / keypoints of the first image that have a
//! keypoint of the second within the tolerance of their projection
//! (repeatable ones). The same evaluator scores an external detector's
//! keypoints and matches (`--external DIR`, as tools/bench_sift writes them
//! for OpenCV), so both are judged identically.

use matchfuse::datasets::{Dataset, Frame};
use matchfuse::error::{Error, Result};
use matchfuse::geometry::Intrinsics;
use matchfuse::sift::{detect_and_describe, match_features, Plane, SiftParams};
use nalgebra::{Point3, Vector2};
use serde::Serialize;
use std::path::Path;
use std::time::Instant;

pub struct SiftBench {
    pub pairs: usize,
    pub gap: usize,
    pub features: usize,
    pub ratio: f32,
    pub contrast: f64,
    pub upsample: bool,
    pub tolerance_px: f64,
}

#[derive(Debug, Clone, Default, Serialize)]
pub struct SiftScore {
    pub pairs: usize,
    pub keypoints_per_image: f64,
    pub matches: usize,
    pub correct: usize,
    pub repeatable: usize,
    pub precision: f64,
    pub recall: f64,
    /// Median detect + describe time per image (ms).
    pub ms_per_image: f64,
    /// Keypoints over all images so far (for `keypoints_per_image`).
    #[serde(skip)]
    keypoints: usize,
}

impl SiftScore {
    /// Add one pair's keypoints and matches: a match is correct when A's
    /// keypoint lands within `tol` px of B's; a keypoint of A is repeatable
    /// when some keypoint of B lies that close to where it lands.
    fn add(
        &mut self,
        k: &Intrinsics,
        (fa, fb): (&Frame, &Frame),
        ka: &[Vector2<f64>],
        kb: &[Vector2<f64>],
        matches: &[(usize, usize)],
        tol: f64,
    ) -> Result<()> {
        let proj = project_all(k, fa, fb, ka)?;
        let tol2 = tol * tol;
        self.pairs += 1;
        self.keypoints += ka.len() + kb.len();
        self.matches += matches.len();
        self.repeatable +=
            proj.iter().filter(|p| p.is_some_and(|p| kb.iter().any(|q| (q - p).norm_squared() <= tol2))).count();
        self.correct +=
            matches.iter().filter(|&&(i, j)| proj[i].is_some_and(|p| (kb[j] - p).norm_squared() <= tol2)).count();
        Ok(())
    }

    fn finish(mut self, times: &mut [f64]) -> SiftScore {
        self.precision = self.correct as f64 / self.matches.max(1) as f64;
        self.recall = self.correct as f64 / self.repeatable.max(1) as f64;
        self.keypoints_per_image = self.keypoints as f64 / (2 * self.pairs).max(1) as f64;
        self.ms_per_image = matchfuse::util::stats::median(times);
        self
    }
}

/// Frame pairs of the benchmark.
pub fn pairs(ds: &Dataset, b: &SiftBench) -> Vec<(usize, usize)> {
    let n = ds.len();
    if n <= b.gap {
        return Vec::new();
    }
    let step = ((n - b.gap) / b.pairs.max(1)).max(1);
    (0..n - b.gap).step_by(step).take(b.pairs).map(|i| (i, i + b.gap)).collect()
}

/// Where each keypoint of A lands in B (None: invalid depth or outside B).
fn project_all(k: &Intrinsics, fa: &Frame, fb: &Frame, kps: &[Vector2<f64>]) -> Result<Vec<Option<Vector2<f64>>>> {
    let (Some(pa), Some(pb)) = (fa.world_from_camera, fb.world_from_camera) else {
        return Err(Error::Usage("bench sift needs a dataset with poses for every frame".into()));
    };
    let b_from_a = pb.inverse() * pa;
    let w = k.width as usize;
    Ok(kps
        .iter()
        .map(|p| {
            let (u, v) = (p.x.round() as isize, p.y.round() as isize);
            if u < 0 || v < 0 || u >= k.width as isize || v >= k.height as isize {
                return None;
            }
            let z = fa.depth_m[v as usize * w + u as usize] as f64;
            if z <= 0.0 {
                return None;
            }
            let q = b_from_a * Point3::from(k.backproject(p.x, p.y, z));
            // Occlusion: B's depth must agree.
            let (x, y) = k.project(&q.coords)?;
            let idx = k.pixel_index(x, y)?;
            let zb = fb.depth_m[idx] as f64;
            if zb <= 0.0 || (zb - q.z).abs() > 0.03 * q.z.max(1.0) {
                return None;
            }
            Some(Vector2::new(x, y))
        })
        .collect())
}

/// Our detector, descriptor and matcher (ratio test, mutual).
pub fn run_ours(ds: &Dataset, b: &SiftBench) -> Result<SiftScore> {
    let params = SiftParams {
        max_features: b.features,
        contrast_threshold: b.contrast,
        upsample: b.upsample,
        ..Default::default()
    };
    let mut s = SiftScore::default();
    let mut times = Vec::new();
    for (a, c) in pairs(ds, b) {
        let frames = [ds.read_frame(a)?, ds.read_frame(c)?];
        let mut feats = Vec::new();
        for f in &frames {
            let t = Instant::now();
            let img = Plane::from_rgb(f.width as usize, f.height as usize, &f.color);
            feats.push(detect_and_describe(&img, &params));
            times.push(t.elapsed().as_secs_f64() * 1e3);
        }
        let m = match_features(&feats[0], &feats[1], b.ratio, true);
        let ka: Vec<Vector2<f64>> = feats[0].keypoints.iter().map(|k| Vector2::new(k.x as f64, k.y as f64)).collect();
        let kb: Vec<Vector2<f64>> = feats[1].keypoints.iter().map(|k| Vector2::new(k.x as f64, k.y as f64)).collect();
        s.add(&ds.intrinsics, (&frames[0], &frames[1]), &ka, &kb, &m, b.tolerance_px)?;
    }
    Ok(s.finish(&mut times))
}

/// Score an external detector: `DIR/pair_K.txt` per pair with lines
/// `a x y` / `b x y` (keypoints in order) and `m i j` (matches), and
/// `DIR/times.txt` with one detect+describe time per image in ms.
pub fn run_external(ds: &Dataset, b: &SiftBench, dir: &Path) -> Result<SiftScore> {
    let mut s = SiftScore::default();
    for (k, (a, c)) in pairs(ds, b).into_iter().enumerate() {
        let path = dir.join(format!("pair_{k}.txt"));
        let text = matchfuse::io::text::read_text(&path)?;
        let (mut ka, mut kb, mut m) = (Vec::new(), Vec::new(), Vec::new());
        for (ln, line) in text.lines().enumerate() {
            let v: Vec<&str> = line.split_whitespace().collect();
            if v.is_empty() {
                continue;
            }
            let bad = || Error::input(&path, format!("line {}: expected `a x y`, `b x y` or `m i j`", ln + 1));
            if v.len() != 3 {
                return Err(bad());
            }
            match v[0] {
                "a" | "b" => {
                    let p = Vector2::new(v[1].parse().map_err(|_| bad())?, v[2].parse().map_err(|_| bad())?);
                    if v[0] == "a" {
                        ka.push(p)
                    } else {
                        kb.push(p)
                    }
                }
                "m" => m.push((v[1].parse::<usize>().map_err(|_| bad())?, v[2].parse::<usize>().map_err(|_| bad())?)),
                _ => return Err(bad()),
            }
        }
        if m.iter().any(|&(i, j)| i >= ka.len() || j >= kb.len()) {
            return Err(Error::input(&path, "a match refers to a keypoint that is not listed"));
        }
        s.add(&ds.intrinsics, (&ds.read_frame(a)?, &ds.read_frame(c)?), &ka, &kb, &m, b.tolerance_px)?;
    }
    let tpath = dir.join("times.txt");
    let mut times: Vec<f64> = matchfuse::io::text::read_text(&tpath)?
        .split_whitespace()
        .map(|t| t.parse::<f64>().map_err(|_| Error::input(&tpath, format!("`{t}` is not a time in ms"))))
        .collect::<Result<_>>()?;
    Ok(s.finish(&mut times))
}

/// The image pairs as text (`colour_a colour_b` per line) for the external tool.
pub fn write_pair_list(ds: &Dataset, b: &SiftBench, path: &Path) -> Result<()> {
    let mut s = String::new();
    for (a, c) in pairs(ds, b) {
        let ca = ds.frames[a].color.as_ref().ok_or_else(|| Error::Usage("bench sift needs colour images".into()))?;
        let cc = ds.frames[c].color.as_ref().ok_or_else(|| Error::Usage("bench sift needs colour images".into()))?;
        s.push_str(&format!("{} {}\n", ca.display(), cc.display()));
    }
    matchfuse::util::atomic::write_bytes(path, s.as_bytes())
}
