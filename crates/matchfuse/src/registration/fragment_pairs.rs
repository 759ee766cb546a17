//! Registration of fragment pairs: candidates by descriptor-space
//! retrieval, then per pair geometric matches (mutual nearest neighbours of
//! the fragment descriptors) and colour matches (SIFT ratio test between
//! every keyframe pair of the two fragments), each verified on its own by
//! RANSAC over 3-D positions and the one verifier (`registration::verify`:
//! overlap and free space, with the fragments' cameras); verified modalities whose
//! models agree are merged, otherwise the stronger one is kept. The inlier
//! correspondences, tagged by source, are the bundle adjuster's input.
//!
//! Cost: retrieval O(fragments · S · R² · d) for R retrieval descriptors per
//! fragment and a shortlist of S partners per fragment (one small GEMM per
//! pair, no registration; the shortlist's own cost is in
//! `registration::retrieval`); registration
//! O(candidates · (keypoints² · d + keyframes² · sift² · 128)) — linear in
//! the fragments for a fixed `candidates_per_fragment`.

use crate::config::pipeline::{MatchingConfig, MatchingMode};
use crate::descriptor::matching::{mutual_matches, nearest};
use crate::error::{Error, Result};
use crate::features::FragmentFeatures;
use crate::registration::pair::Surface;
use crate::registration::ransac::{ransac, RansacParams, RigidEstimator};
use crate::registration::retrieval;
use crate::registration::verify::{Verification, VerifyParams};
use indicatif::ParallelProgressIterator;
use nalgebra::{Isometry3, Point3, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::{HashMap, HashSet};
use std::path::Path;
use std::time::Instant;

/// Occupied cells of a fragment's surface, for a cheap overlap estimate.
pub struct OverlapGrid {
    cells: HashSet<(i32, i32, i32)>,
    /// A sample of the surface points.
    sample: Vec<Vector3<f64>>,
}

const CELL: f64 = 0.025;

fn cell(p: &Vector3<f64>) -> (i32, i32, i32) {
    ((p.x / CELL).floor() as i32, (p.y / CELL).floor() as i32, (p.z / CELL).floor() as i32)
}

impl OverlapGrid {
    pub fn new(cloud: &[[f32; 3]]) -> Self {
        let mut cells = HashSet::new();
        let mut sample = Vec::new();
        for p in cloud {
            let v = Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            if cells.insert(cell(&v)) {
                sample.push(v);
            }
        }
        OverlapGrid { cells, sample }
    }

    /// Fraction of `other`'s surface (moved by `t`) within about 2.5–5 cm of this one.
    pub fn overlap(&self, other: &OverlapGrid, t: &Isometry3<f64>) -> f64 {
        if other.sample.is_empty() {
            return 0.0;
        }
        let hit = other
            .sample
            .iter()
            .filter(|p| {
                let c = cell(&(t * Point3::from(**p)).coords);
                (-1..=1).any(|dz| {
                    (-1..=1).any(|dy| (-1..=1).any(|dx| self.cells.contains(&(c.0 + dx, c.1 + dy, c.2 + dz))))
                })
            })
            .count();
        hit as f64 / other.sample.len() as f64
    }
}

/// A correspondence between feature `a` of fragment A and feature `b` of fragment B.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Correspondence {
    /// 0 = geometry, 1 = colour.
    pub source: u8,
    pub a: u32,
    pub b: u32,
}

/// One modality's verification of a pair.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ModalityResult {
    pub matches: usize,
    pub inliers: usize,
    pub trials: usize,
    /// The verifier's report on the RANSAC model.
    pub verification: Verification,
    /// Enough inliers and accepted by the verifier.
    pub verified: bool,
    /// Maps B into A (4×4 row-major).
    pub transform: [f64; 16],
}

/// Which model a pair keeps (serialised as in `pairs.json`: `""`,
/// `geometry`, `colour`, `both`, `conflict:geometry`, `conflict:colour`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Kept {
    /// Neither modality verified the pair.
    #[serde(rename = "")]
    None,
    #[serde(rename = "geometry")]
    Geometry,
    #[serde(rename = "colour")]
    Colour,
    /// Both verified and agreed (the colour model is kept).
    #[serde(rename = "both")]
    Both,
    /// Both verified but disagreed; the named model was kept.
    #[serde(rename = "conflict:geometry")]
    ConflictGeometry,
    #[serde(rename = "conflict:colour")]
    ConflictColour,
}

impl Kept {
    pub fn is_conflict(self) -> bool {
        matches!(self, Kept::ConflictGeometry | Kept::ConflictColour)
    }
    /// The pair's correspondences include the geometric ones.
    pub fn uses_geometry(self) -> bool {
        matches!(self, Kept::Geometry | Kept::Both | Kept::ConflictGeometry)
    }
    /// The pair's correspondences include the colour ones.
    pub fn uses_colour(self) -> bool {
        matches!(self, Kept::Colour | Kept::Both | Kept::ConflictColour)
    }
}

/// A candidate fragment pair and what matching made of it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PairRecord {
    pub a: usize,
    pub b: usize,
    pub retrieval_score: usize,
    pub geometry: Option<ModalityResult>,
    pub colour: Option<ModalityResult>,
    /// The pair is an edge of the pose graph.
    pub verified: bool,
    pub kept: Kept,
    pub transform: [f64; 16],
    /// Where both modalities verified the pair and agreed: `transform`
    /// refined by point-to-plane ICP between the fragment surfaces.
    #[serde(default)]
    pub refined: Option<[f64; 16]>,
    pub correspondences: Vec<Correspondence>,
    pub seconds: f64,
}

pub fn to_array(t: &Isometry3<f64>) -> [f64; 16] {
    let m = t.to_homogeneous();
    let mut a = [0.0; 16];
    for r in 0..4 {
        for c in 0..4 {
            a[4 * r + c] = m[(r, c)];
        }
    }
    a
}

pub fn from_array(a: &[f64; 16]) -> Isometry3<f64> {
    let m = nalgebra::Matrix4::from_row_slice(a);
    crate::geometry::pose::pose_from_matrix(&m).unwrap_or_else(|_| Isometry3::identity())
}

/// Everything the stage reads per fragment.
pub struct FragmentInput {
    pub geometry: Option<FragmentFeatures>,
    pub colour: Option<FragmentFeatures>,
    /// The fragment's surface with its cameras, for the verifier and ICP.
    pub surface: Surface,
}

/// Mutual matches with a ratio test between two descriptor sets.
fn ratio_mutual(a: &[f32], b: &[f32], dim: usize, ratio: Option<f32>) -> Vec<(usize, usize)> {
    if a.is_empty() || b.is_empty() {
        return Vec::new();
    }
    mutual_matches(&nearest(a, b, dim), ratio)
}

/// The first `r` descriptors of a feature set spread over it evenly.
fn retrieval_subset(f: &FragmentFeatures, r: usize) -> Vec<f32> {
    let n = f.len();
    if n == 0 {
        return Vec::new();
    }
    let step = (n as f64 / r as f64).max(1.0);
    let mut out = Vec::with_capacity(r.min(n) * f.dim);
    let mut x = 0.0;
    while (x as usize) < n && out.len() < r * f.dim {
        out.extend_from_slice(f.descriptor(x as usize));
        x += step;
    }
    out
}

/// Candidate pairs (a < b): consecutive fragments, plus each fragment's
/// `candidates_per_fragment` best partners by retrieval score (mutual
/// ratio-test matches among `retrieval_descriptors` descriptors per
/// modality), the score computed for the pairs of each fragment's
/// `retrieval_shortlist` ([`crate::registration::retrieval`]) only. Returns
/// (a, b, score).
pub fn candidates(frags: &[FragmentInput], cfg: &MatchingConfig, ratio: f32) -> Vec<(usize, usize, usize)> {
    let n = frags.len();
    let r = cfg.retrieval_descriptors;
    let subsets: Vec<(Vec<f32>, Vec<f32>)> = frags
        .iter()
        .map(|f| {
            (
                f.geometry.as_ref().map(|g| retrieval_subset(g, r)).unwrap_or_default(),
                f.colour.as_ref().map(|c| retrieval_subset(c, r)).unwrap_or_default(),
            )
        })
        .collect();
    let gdim = frags.iter().find_map(|f| f.geometry.as_ref().map(|g| g.dim)).unwrap_or(1);
    let modalities = [
        retrieval::Modality { per_fragment: subsets.iter().map(|s| s.0.as_slice()).collect(), dim: gdim },
        retrieval::Modality {
            per_fragment: subsets.iter().map(|s| s.1.as_slice()).collect(),
            dim: crate::sift::DESCRIPTOR_DIM,
        },
    ];
    let lists = retrieval::shortlists(&modalities, n, cfg.retrieval_shortlist);
    // Every pair scored once: the shortlists' pairs and the consecutive ones.
    let mut scored: Vec<(usize, usize)> = (0..n.saturating_sub(1)).map(|a| (a, a + 1)).collect();
    scored.extend(lists.iter().enumerate().flat_map(|(a, l)| l.iter().map(move |&b| (a.min(b), a.max(b)))));
    scored.sort_unstable();
    scored.dedup();
    let scores: Vec<usize> = scored
        .par_iter()
        .map(|&(a, b)| {
            let g = ratio_mutual(&subsets[a].0, &subsets[b].0, gdim, Some(0.95)).len();
            let c = ratio_mutual(&subsets[a].1, &subsets[b].1, crate::sift::DESCRIPTOR_DIM, Some(ratio)).len();
            g + c
        })
        .collect();
    let score: HashMap<(usize, usize), usize> = scored.iter().copied().zip(scores.iter().copied()).collect();
    let mut chosen: HashSet<(usize, usize)> = (0..n.saturating_sub(1)).map(|a| (a, a + 1)).collect();
    for (a, list) in lists.iter().enumerate() {
        let mut others: Vec<(usize, usize)> = list.iter().map(|&b| (b, score[&(a.min(b), a.max(b))])).collect();
        others.sort_by(|x, y| y.1.cmp(&x.1).then(x.0.cmp(&y.0)));
        for &(b, _) in others.iter().take(cfg.candidates_per_fragment) {
            chosen.insert((a.min(b), a.max(b)));
        }
    }
    let mut out: Vec<(usize, usize, usize)> = chosen.into_iter().map(|(a, b)| (a, b, score[&(a, b)])).collect();
    out.sort_unstable();
    out
}

/// RANSAC over matched 3-D positions (B's points onto A's), its model judged by the verifier.
fn verify(
    pa: &[Vector3<f64>],
    pb: &[Vector3<f64>],
    threshold: f64,
    cfg: &MatchingConfig,
    sa: &Surface,
    sb: &Surface,
    seed: u64,
) -> ModalityResult {
    let e = RigidEstimator::new(pb, pa, 0.9);
    let r = ransac(&e, &RansacParams { threshold, seed, ..Default::default() });
    let inliers = r.inliers.len();
    let (model, verification) = match r.model.filter(|_| r.success) {
        Some(m) => {
            let p = VerifyParams { min_overlap: cfg.min_overlap, ..VerifyParams::default() };
            (m, crate::registration::verify::verify(sa, sb, &m, &p))
        }
        None => (Isometry3::identity(), Verification::NO_TRANSFORM),
    };
    let verified = verification.accepted()
        && inliers >= cfg.min_inliers
        && inliers as f64 >= cfg.min_inlier_ratio * pa.len() as f64;
    ModalityResult { matches: pa.len(), inliers, trials: r.trials, verification, verified, transform: to_array(&model) }
}

/// The matches `(i, j)` with `‖a_i − T b_j‖ ≤ threshold`.
fn inliers<'a>(
    fa: &'a FragmentFeatures,
    fb: &'a FragmentFeatures,
    m: &'a [(u32, u32)],
    t: &'a Isometry3<f64>,
    threshold: f64,
) -> impl Iterator<Item = (u32, u32)> + 'a {
    let thr2 = threshold * threshold;
    m.iter().copied().filter(move |&(i, j)| {
        (fa.point(i as usize) - (t * Point3::from(fb.point(j as usize))).coords).norm_squared() <= thr2
    })
}

fn agree(x: &Isometry3<f64>, y: &Isometry3<f64>, cfg: &MatchingConfig) -> bool {
    let d = x.inverse() * y;
    d.rotation.angle().to_degrees() <= cfg.agree_deg && d.translation.vector.norm() <= cfg.agree_m
}

/// Register one pair with the enabled modalities.
pub fn register_pair(
    fa: &FragmentInput,
    fb: &FragmentInput,
    ids: (usize, usize, usize),
    mode: MatchingMode,
    cfg: &MatchingConfig,
    ratio: f32,
) -> PairRecord {
    let t0 = std::time::Instant::now();
    let (a, b, score) = ids;
    let seed = cfg.seed ^ ((a as u64) << 32 | b as u64);
    // Geometry: mutual nearest neighbours of the fragment descriptors.
    let mut geo: Option<(ModalityResult, Vec<(u32, u32)>)> = None;
    if mode.geometry() {
        if let (Some(ga), Some(gb)) = (&fa.geometry, &fb.geometry) {
            let m = ratio_mutual(&ga.descriptors, &gb.descriptors, ga.dim, None);
            let pa: Vec<Vector3<f64>> = m.iter().map(|&(i, _)| ga.point(i)).collect();
            let pb: Vec<Vector3<f64>> = m.iter().map(|&(_, j)| gb.point(j)).collect();
            let res = verify(&pa, &pb, cfg.geometry_threshold_m, cfg, &fa.surface, &fb.surface, seed);
            let pairs: Vec<(u32, u32)> = m.iter().map(|&(i, j)| (i as u32, j as u32)).collect();
            geo = Some((res, pairs));
        }
    }
    // Colour: ratio-test matches between every keyframe pair.
    let mut col: Option<(ModalityResult, Vec<(u32, u32)>)> = None;
    if mode.colour() {
        if let (Some(ca), Some(cb)) = (&fa.colour, &fb.colour) {
            let groups = |f: &FragmentFeatures| -> Vec<(usize, usize)> {
                let mut g = Vec::new();
                let mut s = 0;
                for i in 1..=f.len() {
                    if i == f.len() || f.frames[i] != f.frames[s] {
                        g.push((s, i));
                        s = i;
                    }
                }
                g
            };
            let (ka, kb) = (groups(ca), groups(cb));
            let d = ca.dim;
            let mut pairs: Vec<(u32, u32)> = Vec::new();
            for &(a0, a1) in &ka {
                for &(b0, b1) in &kb {
                    let m =
                        ratio_mutual(&ca.descriptors[a0 * d..a1 * d], &cb.descriptors[b0 * d..b1 * d], d, Some(ratio));
                    pairs.extend(m.into_iter().map(|(i, j)| ((a0 + i) as u32, (b0 + j) as u32)));
                }
            }
            let pa: Vec<Vector3<f64>> = pairs.iter().map(|&(i, _)| ca.point(i as usize)).collect();
            let pb: Vec<Vector3<f64>> = pairs.iter().map(|&(_, j)| cb.point(j as usize)).collect();
            let res = verify(&pa, &pb, cfg.colour_threshold_m, cfg, &fa.surface, &fb.surface, seed ^ 0x5eed);
            col = Some((res, pairs));
        }
    }
    let gv = geo.as_ref().is_some_and(|g| g.0.verified);
    let cv = col.as_ref().is_some_and(|c| c.0.verified);
    let (kept, transform) = match (gv, cv) {
        (false, false) => (Kept::None, Isometry3::identity()),
        (true, false) => (Kept::Geometry, from_array(&geo.as_ref().unwrap().0.transform)),
        (false, true) => (Kept::Colour, from_array(&col.as_ref().unwrap().0.transform)),
        (true, true) => {
            let (g, c) = (&geo.as_ref().unwrap().0, &col.as_ref().unwrap().0);
            let (tg, tc) = (from_array(&g.transform), from_array(&c.transform));
            if agree(&tg, &tc, cfg) {
                // Colour inliers are the more precise (pixel-accurate keypoints); keep its model as the pair's.
                (Kept::Both, tc)
            } else {
                // The models disagree: keep the one the other modality's matches support more, each
                // modality's support counted relative to its own best model (a wrong model explains
                // its own matches but few of the other modality's).
                let (gm, cm) = (&geo.as_ref().unwrap().1, &col.as_ref().unwrap().1);
                let (ga, gb) = (fa.geometry.as_ref().unwrap(), fb.geometry.as_ref().unwrap());
                let (ca, cb) = (fa.colour.as_ref().unwrap(), fb.colour.as_ref().unwrap());
                let support = |t: &Isometry3<f64>| {
                    let g = inliers(ga, gb, gm, t, cfg.geometry_threshold_m).count() as f64 / g.inliers.max(1) as f64;
                    let c = inliers(ca, cb, cm, t, cfg.colour_threshold_m).count() as f64 / c.inliers.max(1) as f64;
                    g.min(1.0) + c.min(1.0)
                };
                if support(&tg) > support(&tc) {
                    (Kept::ConflictGeometry, tg)
                } else {
                    (Kept::ConflictColour, tc)
                }
            }
        }
    };
    let verified = gv || cv;
    // Two independent modalities agreeing make the pair trustworthy enough
    // for a dense refinement (a wrong pair would pull the map the harder).
    let refined = match kept {
        Kept::Both => {
            let coarse = crate::registration::pair::icp(&fa.surface, &fb.surface, transform, 0.05, 15);
            let fine = crate::registration::pair::icp(&fa.surface, &fb.surface, coarse, 0.02, 15);
            agree(&transform, &fine, cfg).then(|| to_array(&fine))
        }
        _ => None,
    };
    let mut correspondences = Vec::new();
    if verified {
        let use_geo = gv && kept.uses_geometry();
        let use_col = cv && kept.uses_colour();
        if use_geo {
            let (ga, gb) = (fa.geometry.as_ref().unwrap(), fb.geometry.as_ref().unwrap());
            correspondences.extend(
                inliers(ga, gb, &geo.as_ref().unwrap().1, &transform, cfg.geometry_threshold_m)
                    .map(|(a, b)| Correspondence { source: 0, a, b }),
            );
        }
        if use_col {
            let (ca, cb) = (fa.colour.as_ref().unwrap(), fb.colour.as_ref().unwrap());
            correspondences.extend(
                inliers(ca, cb, &col.as_ref().unwrap().1, &transform, cfg.colour_threshold_m)
                    .map(|(a, b)| Correspondence { source: 1, a, b }),
            );
        }
    }
    PairRecord {
        a,
        b,
        retrieval_score: score,
        geometry: geo.map(|g| g.0),
        colour: col.map(|c| c.0),
        verified,
        kept,
        transform: to_array(&transform),
        refined,
        correspondences,
        seconds: t0.elapsed().as_secs_f64(),
    }
}

impl FragmentInput {
    /// Fragment `k` of `set` with its features (of the modalities given).
    pub fn load(
        set: &crate::fragments::FragmentSet,
        k: usize,
        geometry: Option<FragmentFeatures>,
        colour: Option<FragmentFeatures>,
    ) -> Result<Self> {
        let cloud = set.read_cloud(k)?;
        let surface = Surface::of_file(&cloud, &set.cloud_path(k), None)?;
        Ok(Self { geometry, colour, surface })
    }
}

/// The matching section of report.json: candidates, what verified them, cost.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MatchingSummary {
    pub mode: String,
    pub fragments: usize,
    pub all_pairs: usize,
    pub candidate_pairs: usize,
    pub verified_pairs: usize,
    pub verified_by: VerifiedBy,
    pub correspondences: usize,
    pub retrieval_seconds: f64,
    pub seconds_per_pair: f64,
}

/// How many pairs each modality verified, and in how many they disagreed.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct VerifiedBy {
    pub geometry: usize,
    pub colour: usize,
    pub conflicts: usize,
}

/// Retrieve candidate pairs among `inputs` and register each (in parallel,
/// with a progress bar): every candidate's record, and the summary.
pub fn register_all(
    inputs: &[FragmentInput],
    mode: MatchingMode,
    cfg: &MatchingConfig,
    ratio: f32,
) -> (Vec<PairRecord>, MatchingSummary) {
    let t_ret = Instant::now();
    let cands = candidates(inputs, cfg, ratio);
    let retrieval_seconds = t_ret.elapsed().as_secs_f64();
    let recs = register_candidates(inputs, &cands, |_| None, mode, cfg, ratio);
    let summary = summarise(mode, inputs.len(), &recs, retrieval_seconds);
    (recs, summary)
}

/// Register the candidate pairs `cands` (as [`candidates`] lists them), in
/// order; a pair that `known` already holds (by its index in `cands`: a
/// workflow unit registered it) is taken as it is.
pub fn register_candidates(
    inputs: &[FragmentInput],
    cands: &[(usize, usize, usize)],
    known: impl Fn(usize) -> Option<PairRecord> + Sync,
    mode: MatchingMode,
    cfg: &MatchingConfig,
    ratio: f32,
) -> Vec<PairRecord> {
    let pb = crate::util::progress_bar(cands.len() as u64, "pairs");
    let recs: Vec<PairRecord> = cands
        .par_iter()
        .enumerate()
        .progress_with(pb.clone())
        .map(|(i, &(a, b, s))| {
            known(i).unwrap_or_else(|| register_pair(&inputs[a], &inputs[b], (a, b, s), mode, cfg, ratio))
        })
        .collect();
    pb.finish_and_clear();
    recs
}

/// The matching section of `recs`, the records of `n` fragments' candidates.
pub fn summarise(mode: MatchingMode, n: usize, recs: &[PairRecord], retrieval_seconds: f64) -> MatchingSummary {
    MatchingSummary {
        mode: mode.name().to_string(),
        fragments: n,
        all_pairs: n * n.saturating_sub(1) / 2,
        candidate_pairs: recs.len(),
        verified_pairs: recs.iter().filter(|r| r.verified).count(),
        verified_by: VerifiedBy {
            geometry: recs.iter().filter(|r| r.geometry.as_ref().is_some_and(|g| g.verified)).count(),
            colour: recs.iter().filter(|r| r.colour.as_ref().is_some_and(|g| g.verified)).count(),
            conflicts: recs.iter().filter(|r| r.kept.is_conflict()).count(),
        },
        correspondences: recs.iter().map(|r| r.correspondences.len()).sum(),
        retrieval_seconds,
        seconds_per_pair: recs.iter().map(|r| r.seconds).sum::<f64>() / recs.len().max(1) as f64,
    }
}

/// Read `pairs.json` (every candidate pair's record).
pub fn read_pairs(path: &Path) -> Result<Vec<PairRecord>> {
    let s = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    serde_json::from_str(&s).map_err(|e| Error::input(path, format!("pairs: {e}")))
}
