//! Mapping: the fragments' world poses from their odometry and verified pairs. A global start from rotation synchronisation and
//! translation averaging (or the odometry chain); a pose graph of the
//! odometry links and the verified pairs optimised with a line process
//! ([`crate::ba::linegraph`]), which switches off the pairs that no cycle of
//! the graph supports; the correspondences of the pairs left merged into
//! landmark tracks (union-find over features); bundle adjustment, and
//! rejection of pair edges that the adjusted map does not support (worst
//! first, re-solving after each), so a wrong loop closure cannot bend the map.
//!
//! Cost: init two LPs over the pose graph; the line process a dense
//! 6·fragments system per iteration; union-find O(correspondences · α); BA
//! per round as in [`crate::ba`]; at most `max_rejections` rounds.

pub mod depth_check;

use crate::ba::init::{global_poses, InitSummary, RelativeEdge};
use crate::ba::linegraph::{self, GraphEdge, LineProcessParams};
use crate::ba::{solve, BaParams, Observation, Problem, Summary};
use crate::config::pipeline::{BaConfig, BaInit};
use crate::datasets::Dataset;
use crate::error::{Error, Result};
use crate::eval;
use crate::features::FragmentFeatures;
use crate::fragments::{fragment_truth, FragmentSet};
use crate::geometry::Pose;
use crate::registration::fragment_pairs::{from_array, PairRecord};
use crate::registration::groundtruth::information;
use depth_check::{FragmentAgreement, PairDepthCheck};
use nalgebra::{Isometry3, Point3, Vector3};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap};

/// Per fragment: its features by source (0 geometry, 1 colour).
pub struct FragmentObs<'a> {
    pub sources: [Option<&'a FragmentFeatures>; 2],
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RejectedEdge {
    pub a: usize,
    pub b: usize,
    pub kept: crate::registration::fragment_pairs::Kept,
    pub median_residual_m: f64,
}

/// A pair edge the line process switched off before BA.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SwitchedEdge {
    pub a: usize,
    pub b: usize,
    pub kept: crate::registration::fragment_pairs::Kept,
    /// Its final line-process weight (below the prune threshold).
    pub line: f64,
    /// RMS displacement of its points between its transform and the graph's poses (m).
    pub residual_m: f64,
}

/// What the line process did.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct LineProcessReport {
    /// The settings of the final pass (its scale: the configured floor, or
    /// three times the pair edges' median residual).
    pub params: LineProcessParams,
    pub iterations: usize,
    /// Pair edges it saw.
    pub pair_edges: usize,
    pub switched_off: Vec<SwitchedEdge>,
    /// Smallest weight among the pair edges it kept (1 when none).
    pub min_kept_line: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct OptimiseReport {
    pub init: String,
    pub init_summary: Option<InitSummary>,
    pub rounds: Vec<Summary>,
    /// The line process over the pose graph (absent when disabled).
    pub line_process: Option<LineProcessReport>,
    pub rejected: Vec<RejectedEdge>,
    pub edges: usize,
    pub odometry_edges: usize,
    pub landmarks: usize,
    pub observations: usize,
    pub observations_geometry: usize,
    pub observations_colour: usize,
    pub observations_odometry: usize,
    /// Virtual correspondences of ICP-refined pairs.
    pub observations_refined: usize,
    /// Tracks dropped because one fragment saw them at places too far apart.
    pub inconsistent_tracks: usize,
    /// Fragments not connected to the first by any edge (placed by odometry).
    pub unconnected: Vec<usize>,
    pub seconds: f64,
}

struct UnionFind {
    parent: Vec<u32>,
}

impl UnionFind {
    fn new(n: usize) -> Self {
        UnionFind { parent: (0..n as u32).collect() }
    }
    fn find(&mut self, x: u32) -> u32 {
        let mut r = x;
        while self.parent[r as usize] != r {
            r = self.parent[r as usize];
        }
        let mut y = x;
        while self.parent[y as usize] != r {
            let next = self.parent[y as usize];
            self.parent[y as usize] = r;
            y = next;
        }
        r
    }
    fn union(&mut self, a: u32, b: u32) {
        let (ra, rb) = (self.find(a), self.find(b));
        if ra != rb {
            self.parent[ra.max(rb) as usize] = ra.min(rb);
        }
    }
}

/// The link between consecutive fragments k → k+1 (maps k+1 into k) and whether tracking produced it.
pub struct Link {
    pub relative: Isometry3<f64>,
    pub ok: bool,
}

/// Where a BA observation comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum ObsSource {
    /// A track of geometric (3DMatch) keypoint matches.
    Geometry,
    /// A track of colour (SIFT) matches.
    Colour,
    /// A virtual correspondence along an odometry link.
    Odometry,
    /// A virtual correspondence of a pair refined by dense ICP.
    Refined,
}

impl ObsSource {
    /// The feature source of index `s` of `FragmentObs::sources`.
    fn feature(s: usize) -> ObsSource {
        if s == 0 {
            ObsSource::Geometry
        } else {
            ObsSource::Colour
        }
    }
}

/// Tracks → a BA problem at the given starting poses. Returns the problem
/// and, per observation, its source.
fn build_problem(
    frags: &[FragmentObs],
    pairs: &[&PairRecord],
    links: &[Link],
    start: &[Isometry3<f64>],
    cfg: &BaConfig,
) -> (Problem, Vec<ObsSource>, usize) {
    let n = frags.len();
    // Global node ids: fragment-major, geometry then colour.
    let mut offset = vec![[0u32; 2]; n];
    let mut total = 0u32;
    for (f, off) in frags.iter().zip(offset.iter_mut()) {
        for (o, src) in off.iter_mut().zip(&f.sources) {
            *o = total;
            total += src.map_or(0, |x| x.len() as u32);
        }
    }
    let mut uf = UnionFind::new(total as usize);
    for p in pairs {
        for c in &p.correspondences {
            let s = c.source as usize;
            uf.union(offset[p.a][s] + c.a, offset[p.b][s] + c.b);
        }
    }
    // Members of each track, as (fragment, source, index).
    let mut used: Vec<bool> = vec![false; total as usize];
    for p in pairs {
        for c in &p.correspondences {
            let s = c.source as usize;
            used[(offset[p.a][s] + c.a) as usize] = true;
            used[(offset[p.b][s] + c.b) as usize] = true;
        }
    }
    let mut tracks: HashMap<u32, Vec<(usize, usize, usize)>> = HashMap::new();
    for (k, (f, off)) in frags.iter().zip(&offset).enumerate() {
        for (s, (src, &o)) in f.sources.iter().zip(off).enumerate() {
            let len = src.map_or(0, |x| x.len());
            for i in 0..len {
                let id = o + i as u32;
                if used[id as usize] {
                    tracks.entry(uf.find(id)).or_default().push((k, s, i));
                }
            }
        }
    }
    let mut roots: Vec<u32> = tracks.keys().copied().collect();
    roots.sort_unstable();
    let mut problem = Problem { poses: start.to_vec(), fixed: (0..n).map(|k| k == 0).collect(), ..Default::default() };
    let mut sources = Vec::new();
    let mut inconsistent = 0;
    for r in roots {
        let members = &tracks[&r];
        // One observation per fragment: the mean of its members, if they agree.
        let mut per: Vec<(usize, Vector3<f64>, f64, usize, ObsSource)> = Vec::new();
        let mut ok = true;
        let mut k_prev = usize::MAX;
        let mut group: Vec<(Vector3<f64>, f64, ObsSource)> = Vec::new();
        let flush = |k: usize,
                     group: &mut Vec<(Vector3<f64>, f64, ObsSource)>,
                     per: &mut Vec<(usize, Vector3<f64>, f64, usize, ObsSource)>,
                     ok: &mut bool| {
            if group.is_empty() {
                return;
            }
            let mean = group.iter().map(|g| g.0).sum::<Vector3<f64>>() / group.len() as f64;
            let smax = group.iter().map(|g| g.1).fold(0.0, f64::max);
            if group.iter().any(|g| (g.0 - mean).norm() > (3.0 * smax).max(0.02)) {
                *ok = false;
            }
            let smin = group.iter().map(|g| g.1).fold(f64::INFINITY, f64::min);
            per.push((k, mean, smin, group.len(), group[0].2));
            group.clear();
        };
        for &(k, s, i) in members {
            if k != k_prev {
                flush(k_prev, &mut group, &mut per, &mut ok);
                k_prev = k;
            }
            let f = frags[k].sources[s].unwrap();
            group.push((f.point(i), f.sigma[i] as f64, ObsSource::feature(s)));
        }
        flush(k_prev, &mut group, &mut per, &mut ok);
        if !ok {
            inconsistent += 1;
            continue;
        }
        if per.len() < 2 {
            continue;
        }
        let l = problem.landmarks.len();
        let x =
            per.iter().map(|(k, p, ..)| (start[*k] * Point3::from(*p)).coords).sum::<Vector3<f64>>() / per.len() as f64;
        problem.landmarks.push(x);
        for (k, p, sigma, _, s) in per {
            problem.observations.push(Observation { pose: k, landmark: l, point: p, sigma });
            sources.push(s);
        }
    }
    // Odometry links as virtual correspondences.
    if cfg.odometry {
        for (k, link) in links.iter().enumerate() {
            if !link.ok || k + 1 >= n {
                continue;
            }
            let f = frags[k + 1].sources[0].or(frags[k + 1].sources[1]);
            let Some(f) = f.filter(|f| !f.is_empty()) else { continue };
            let step = (f.len() / cfg.odometry_points).max(1);
            for i in (0..f.len()).step_by(step).take(cfg.odometry_points) {
                let p = f.point(i);
                let q = (link.relative * Point3::from(p)).coords;
                let l = problem.landmarks.len();
                problem.landmarks.push((start[k + 1] * Point3::from(p)).coords);
                problem.observations.push(Observation {
                    pose: k + 1,
                    landmark: l,
                    point: p,
                    sigma: cfg.odometry_sigma_m,
                });
                problem.observations.push(Observation { pose: k, landmark: l, point: q, sigma: cfg.odometry_sigma_m });
                sources.push(ObsSource::Odometry);
                sources.push(ObsSource::Odometry);
            }
        }
    }
    // ICP-refined pairs (both modalities agreed) as virtual correspondences
    // at the pair's own matched points, as precise as the odometry links.
    for p in pairs {
        let Some(refined) = p.refined.as_ref() else { continue };
        let t = from_array(refined);
        let step = (p.correspondences.len() / cfg.odometry_points).max(1);
        for c in p.correspondences.iter().step_by(step).take(cfg.odometry_points) {
            let pb = frags[p.b].sources[c.source as usize].unwrap().point(c.b as usize);
            let qa = (t * Point3::from(pb)).coords;
            let l = problem.landmarks.len();
            problem.landmarks.push((start[p.b] * Point3::from(pb)).coords);
            problem.observations.push(Observation { pose: p.b, landmark: l, point: pb, sigma: cfg.odometry_sigma_m });
            problem.observations.push(Observation { pose: p.a, landmark: l, point: qa, sigma: cfg.odometry_sigma_m });
            sources.push(ObsSource::Refined);
            sources.push(ObsSource::Refined);
        }
    }
    (problem, sources, inconsistent)
}

/// Inliers for a pair edge of weight 1 in the global initialisation, and the largest weight.
const EDGE_WEIGHT_INLIERS: f64 = 50.0;
const EDGE_WEIGHT_MAX: f64 = 4.0;

/// The start poses, the global initialisation's summary (None for the
/// odometry start) and the fragments it could not reach.
type StartPoses = (Vec<Isometry3<f64>>, Option<InitSummary>, Vec<usize>);

/// Starting poses: the odometry chain, or global averaging over the pair
/// edges and links (fragments it cannot reach are chained from the previous one).
fn start_poses(
    n: usize,
    odometry: &[Isometry3<f64>],
    pairs: &[&PairRecord],
    links: &[Link],
    cfg: &BaConfig,
) -> Result<StartPoses, String> {
    let mut edges: Vec<RelativeEdge> = pairs
        .iter()
        // A pair's vote grows with its support: a few dozen inliers (the level a wrong
        // registration on flat walls reaches) weigh less than one odometry link.
        .map(|p| RelativeEdge {
            i: p.a,
            j: p.b,
            relative: from_array(&p.transform),
            weight: (p.correspondences.len() as f64 / EDGE_WEIGHT_INLIERS).min(EDGE_WEIGHT_MAX),
        })
        .collect();
    if cfg.odometry {
        for (k, l) in links.iter().enumerate() {
            if l.ok && k + 1 < n {
                edges.push(RelativeEdge { i: k, j: k + 1, relative: l.relative, weight: cfg.odometry_init_weight });
            }
        }
    }
    let (global, summary) = match cfg.init {
        BaInit::Odometry => (odometry.iter().map(|p| Some(*p)).collect::<Vec<_>>(), None),
        BaInit::Global => {
            let (g, s) = global_poses(n, &edges, 0, odometry[0])?;
            (g, Some(s))
        }
    };
    // Connectivity over the edges BA will see (for the report and the fallback).
    let reach = reachable_from_first(n, &edges);
    let mut poses = Vec::with_capacity(n);
    let mut unconnected = Vec::new();
    for k in 0..n {
        if !reach[k] {
            unconnected.push(k);
        }
        let p = match global[k] {
            Some(p) if reach[k] || cfg.init == BaInit::Odometry => p,
            _ => {
                let prev: Isometry3<f64> = if k == 0 { odometry[0] } else { poses[k - 1] };
                prev * links.get(k.wrapping_sub(1)).map_or(Isometry3::identity(), |l| l.relative)
            }
        };
        poses.push(p);
    }
    Ok((poses, summary, unconnected))
}

/// Which fragments the edges connect to the first.
fn reachable_from_first(n: usize, edges: &[RelativeEdge]) -> Vec<bool> {
    let mut adj = vec![Vec::new(); n];
    for e in edges {
        adj[e.i].push(e.j);
        adj[e.j].push(e.i);
    }
    let mut seen = vec![false; n];
    if n == 0 {
        return seen;
    }
    seen[0] = true;
    let mut stack = vec![0];
    while let Some(v) = stack.pop() {
        for &w in &adj[v] {
            if !seen[w] {
                seen[w] = true;
                stack.push(w);
            }
        }
    }
    seen
}

/// Median residual ‖T_a p_a − T_b p_b‖ over a pair's correspondences.
fn edge_residual(p: &PairRecord, frags: &[FragmentObs], poses: &[Isometry3<f64>]) -> f64 {
    let mut r: Vec<f64> = p
        .correspondences
        .iter()
        .map(|c| {
            let s = c.source as usize;
            let pa = frags[p.a].sources[s].unwrap().point(c.a as usize);
            let pb = frags[p.b].sources[s].unwrap().point(c.b as usize);
            ((poses[p.a] * Point3::from(pa)) - (poses[p.b] * Point3::from(pb))).norm()
        })
        .collect();
    crate::util::stats::median(&mut r)
}

/// The verified pairs with correspondences, but those in `left_out`.
fn active_pairs<'r>(records: &'r [PairRecord], left_out: &[[usize; 2]]) -> Vec<&'r PairRecord> {
    records.iter().filter(|p| p.verified && !p.correspondences.is_empty() && !left_out.contains(&[p.a, p.b])).collect()
}

/// Optimise the fragment poses (world_from_fragment) over the verified
/// pairs but those in `left_out` (the depth check's).
pub fn optimise(
    frags: &[FragmentObs],
    records: &[PairRecord],
    left_out: &[[usize; 2]],
    odometry: &[Isometry3<f64>],
    links: &[Link],
    cfg: &BaConfig,
) -> Result<(Vec<Isometry3<f64>>, OptimiseReport), String> {
    let t0 = std::time::Instant::now();
    let n = frags.len();
    let params = BaParams::from_config(cfg);
    let mut active = active_pairs(records, left_out);
    let line_process =
        if cfg.line_process { Some(switch_off(frags, &mut active, odometry, links, cfg)?) } else { None };
    let mut rejected = Vec::new();
    let mut rounds = Vec::new();
    loop {
        let (start, init_summary, unconnected) = start_poses(n, odometry, &active, links, cfg)?;
        let (mut problem, sources, inconsistent) = build_problem(frags, &active, links, &start, cfg);
        let s = solve(&mut problem, &params)?;
        rounds.push(s);
        let poses = problem.poses.clone();
        // The worst edge beyond the threshold, if any.
        let worst = active
            .iter()
            .enumerate()
            .map(|(i, p)| (i, edge_residual(p, frags, &poses)))
            .filter(|(_, r)| *r > cfg.reject_edge_m)
            .max_by(|a, b| a.1.total_cmp(&b.1));
        match worst {
            Some((i, r)) if rejected.len() < cfg.max_rejections => {
                let p = active.remove(i);
                rejected.push(RejectedEdge { a: p.a, b: p.b, kept: p.kept, median_residual_m: r });
            }
            _ => {
                let count = |x: ObsSource| sources.iter().filter(|&&s| s == x).count();
                let report = OptimiseReport {
                    init: match cfg.init {
                        BaInit::Global => "global".into(),
                        BaInit::Odometry => "odometry".into(),
                    },
                    init_summary,
                    line_process,
                    edges: active.len(),
                    odometry_edges: if cfg.odometry { links.iter().filter(|l| l.ok).count() } else { 0 },
                    landmarks: problem.landmarks.len(),
                    observations: problem.observations.len(),
                    observations_geometry: count(ObsSource::Geometry),
                    observations_colour: count(ObsSource::Colour),
                    observations_odometry: count(ObsSource::Odometry),
                    observations_refined: count(ObsSource::Refined),
                    inconsistent_tracks: inconsistent,
                    unconnected,
                    rounds,
                    rejected,
                    seconds: t0.elapsed().as_secs_f64(),
                };
                return Ok((poses, report));
            }
        }
    }
}

/// The pair edges' and odometry links' pose graph (from the global start),
/// optimised with a line process; the pair edges it switches off leave
/// `active`.
fn switch_off(
    frags: &[FragmentObs],
    active: &mut Vec<&PairRecord>,
    odometry: &[Isometry3<f64>],
    links: &[Link],
    cfg: &BaConfig,
) -> Result<LineProcessReport, String> {
    let n = frags.len();
    let params = LineProcessParams { scale_m: cfg.line_process_scale_m, ..Default::default() };
    let (start, _, _) = start_poses(n, odometry, active, links, cfg)?;
    let info = |pts: &[Vector3<f64>]| information(pts) / pts.len().max(1) as f64;
    let mut edges = Vec::new();
    if cfg.odometry {
        for (k, link) in links.iter().enumerate() {
            if !link.ok {
                continue;
            }
            let Some(f) = frags.get(k + 1).and_then(|f| f.sources[0].or(f.sources[1])).filter(|f| !f.is_empty()) else {
                continue;
            };
            let step = (f.len() / LINK_POINTS).max(1);
            let pts: Vec<Vector3<f64>> = (0..f.len()).step_by(step).map(|i| f.point(i)).collect();
            edges.push(GraphEdge {
                i: k,
                j: k + 1,
                relative: link.relative,
                information: info(&pts),
                weight: cfg.odometry_init_weight * EDGE_WEIGHT_MAX,
                switchable: false,
            });
        }
    }
    let first_pair = edges.len();
    for p in active.iter() {
        let pts: Vec<Vector3<f64>> = p
            .correspondences
            .iter()
            .map(|c| frags[p.b].sources[c.source as usize].expect("features of a pair").point(c.b as usize))
            .collect();
        edges.push(GraphEdge {
            i: p.a,
            j: p.b,
            relative: from_array(p.refined.as_ref().unwrap_or(&p.transform)),
            information: info(&pts),
            weight: (p.correspondences.len() as f64 / EDGE_WEIGHT_INLIERS).min(EDGE_WEIGHT_MAX),
            switchable: true,
        });
    }
    // The scale follows how consistent the graph is: a pass at the
    // configured scale (the floor), then again at three times the median
    // residual of the pair edges when that is larger. On real fragments
    // our own tracking bends each fragment by centimetres, so correct
    // closures disagree with the odometry by that much; a wrong closure
    // disagrees by far more.
    let first = linegraph::optimise(&start, 0, &edges, &params);
    let median = crate::util::stats::median(&mut first.residual_m[first_pair..].to_vec());
    let params = LineProcessParams { scale_m: line_process_scale(params.scale_m, median), ..params };
    let r =
        if params.scale_m > cfg.line_process_scale_m { linegraph::optimise(&start, 0, &edges, &params) } else { first };
    let mut switched_off = Vec::new();
    let mut min_kept_line: f64 = 1.0;
    let mut keep = Vec::with_capacity(active.len());
    for (k, p) in active.iter().enumerate() {
        let e = first_pair + k;
        if r.kept(e, &params) {
            min_kept_line = min_kept_line.min(r.line[e]);
            keep.push(*p);
        } else {
            switched_off.push(SwitchedEdge {
                a: p.a,
                b: p.b,
                kept: p.kept,
                line: r.line[e],
                residual_m: r.residual_m[e],
            });
        }
    }
    let pair_edges = active.len();
    *active = keep;
    Ok(LineProcessReport { params, iterations: r.iterations, pair_edges, switched_off, min_kept_line })
}

/// The line-process scale as a multiple of the pair edges' median residual.
const SCALE_PER_MEDIAN: f64 = 3.0;

/// The line-process scale for the pair edges' median residual: three
/// times it, at least `floor` and at most `MAX_SCALE_PER_FLOOR` times
/// `floor`. A closure decimetres off the graph is wrong however many others
/// agree with it: when wrong closures are the majority (a flat-walled room
/// registered by geometry), their median would otherwise set the scale and
/// nothing would be switched off.
fn line_process_scale(floor: f64, median: f64) -> f64 {
    (SCALE_PER_MEDIAN * median).min(MAX_SCALE_PER_FLOOR * floor).max(floor)
}

/// The adaptive scale's bound as a multiple of `ba.line_process_scale_m`:
/// 25 cm at the default 5 cm. Correct closures between our fragments
/// disagree with the graph by the tracking's bend, centimetres (1–3 cm mean,
/// up to 8 cm, on real Kinect fragments).
const MAX_SCALE_PER_FLOOR: f64 = 5.0;

/// Points of a fragment that stand for an odometry link in the line process.
const LINK_POINTS: usize = 200;

/// The BA problem of the final round, for export (`tools/bench_ba`).
pub fn final_problem(
    frags: &[FragmentObs],
    records: &[PairRecord],
    left_out: &[[usize; 2]],
    odometry: &[Isometry3<f64>],
    links: &[Link],
    cfg: &BaConfig,
    report: &OptimiseReport,
) -> Result<Problem, String> {
    let off = |p: &PairRecord| {
        report.rejected.iter().any(|r| r.a == p.a && r.b == p.b)
            || report.line_process.as_ref().is_some_and(|l| l.switched_off.iter().any(|r| r.a == p.a && r.b == p.b))
    };
    let active: Vec<&PairRecord> = active_pairs(records, left_out).into_iter().filter(|p| !off(p)).collect();
    let (start, _, _) = start_poses(frags.len(), odometry, &active, links, cfg)?;
    Ok(build_problem(frags, &active, links, &start, cfg).0)
}

/// The BA section of report.json (and `ba.json`): the optimisation, the
/// depth check of every verified pair, the pairs it left out, the
/// fragments it judged bent and, where the dataset has poses, BA from the
/// other start for comparison.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BaSection {
    #[serde(flatten)]
    pub optimise: OptimiseReport,
    pub depth_check: Option<Vec<PairDepthCheck>>,
    pub depth_contradicted: Vec<[usize; 2]>,
    pub depth_check_fragments: DepthCheckFragments,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub init_comparison: Option<InitComparison>,
}

/// Per fragment, its pairs' agreement with the depth, and which are bent.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct DepthCheckFragments {
    pub median_share: Option<f64>,
    pub fragments: Vec<FragmentAgreement>,
    pub bent: Vec<usize>,
}

/// BA from each start against the dataset's fragment poses.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct InitComparison {
    /// Fragment ATE by start (`global`, `odometry`) and of the odometry chain without BA.
    pub fragment_ate_rmse_m: BTreeMap<String, Option<f64>>,
    /// Pair edges rejected by BA, by start.
    pub rejected_edges: BTreeMap<String, usize>,
}

impl BaSection {
    /// Pairs BA rejected.
    pub fn rejected(&self) -> Vec<[usize; 2]> {
        self.optimise.rejected.iter().map(|e| [e.a, e.b]).collect()
    }

    /// Pairs the line process switched off.
    pub fn switched_off(&self) -> Vec<[usize; 2]> {
        self.optimise.line_process.iter().flat_map(|l| &l.switched_off).map(|e| [e.a, e.b]).collect()
    }

    /// What the terminal says about it.
    pub fn summary_lines(&self) -> Vec<String> {
        let pairs = |ps: &[[usize; 2]]| ps.iter().map(|[a, b]| format!("({a}, {b})")).collect::<Vec<_>>().join(" ");
        let mut out = Vec::new();
        if !self.depth_contradicted.is_empty() {
            out.push(format!(
                "depth check: {} verified pair(s) contradicted by the depth frames, left out: {}",
                self.depth_contradicted.len(),
                pairs(&self.depth_contradicted)
            ));
        }
        let f = &self.depth_check_fragments;
        if !f.bent.is_empty() {
            out.push(format!(
                "depth check: fragments {:?} bent (their pairs agree with the depth clearly worse than the run's median {:.0}%)",
                f.bent,
                100.0 * f.median_share.unwrap_or(0.0)
            ));
        }
        let rep = &self.optimise;
        if let Some(l) = &rep.line_process {
            let off = self.switched_off();
            out.push(format!(
                "line process: {} of {} pair edges switched off{}",
                off.len(),
                l.pair_edges,
                if off.is_empty() { String::new() } else { format!(": {}", pairs(&off)) }
            ));
        }
        if let Some(r) = rep.rounds.last() {
            out.push(format!(
                "ba: {} poses, {} landmarks, {} observations; cost {:.4e} -> {:.4e} in {} iterations ({}), {} edges rejected",
                r.poses, r.landmarks, r.observations, r.initial_cost, r.final_cost, r.iterations, r.termination, rep.rejected.len()
            ));
        }
        out
    }
}

/// What [`adjust`] works on: the dataset and its fragment set (for the
/// depth check and the dataset's poses), each fragment's features, the
/// pair records, the odometry (base poses and links) and the settings.
pub struct AdjustInput<'a> {
    pub ds: &'a Dataset,
    pub set: &'a FragmentSet,
    pub frags: &'a [FragmentObs<'a>],
    pub records: &'a [PairRecord],
    pub bases: &'a [Pose],
    pub links: &'a [Link],
    pub cfg: &'a BaConfig,
}

/// The depth check, the line process and BA: the fragments' world poses,
/// the section, and the final BA problem (for `tools/bench_ba`).
pub fn adjust(inp: &AdjustInput) -> Result<(Vec<Pose>, BaSection, Problem)> {
    let (frags, records, bases, links, cfg) = (inp.frags, inp.records, inp.bases, inp.links, inp.cfg);
    let truth = fragment_truth(inp.ds, inp.set, frags.len())?;
    // The raw depth's word on each verified pair; the contradicted ones stay out.
    let checks = if cfg.depth_check {
        Some(depth_check::check_pairs(inp.ds, inp.set, records, bases, truth.as_deref())?)
    } else {
        None
    };
    let contradicted: Vec<[usize; 2]> =
        checks.iter().flatten().filter(|c| c.contradicted).map(|c| [c.a, c.b]).collect();
    let (poses, rep) = optimise(frags, records, &contradicted, bases, links, cfg).map_err(Error::Internal)?;
    let problem = final_problem(frags, records, &contradicted, bases, links, cfg, &rep).map_err(Error::Internal)?;
    let mut wrong: Vec<[usize; 2]> = rep.rejected.iter().map(|e| [e.a, e.b]).collect();
    wrong.extend(rep.line_process.iter().flat_map(|l| &l.switched_off).map(|e| [e.a, e.b]));
    let (per_fragment, median_share) = depth_check::fragment_agreement(checks.as_deref().unwrap_or(&[]), &wrong);
    let bent: Vec<usize> = per_fragment.iter().filter(|f| f.bent).map(|f| f.fragment).collect();
    // BA from the other start, for comparison, when the truth can say which is better.
    let init_comparison = match truth {
        Some(truth) => {
            let mut other = cfg.clone();
            other.init = match cfg.init {
                BaInit::Global => BaInit::Odometry,
                BaInit::Odometry => BaInit::Global,
            };
            let (alt, alt_rep) =
                optimise(frags, records, &contradicted, bases, links, &other).map_err(Error::Internal)?;
            let err = |ps: &[Pose]| eval::trajectory_error(ps, &truth).map(|e| e.ate_rmse_m);
            Some(InitComparison {
                fragment_ate_rmse_m: BTreeMap::from([
                    (rep.init.clone(), err(&poses)),
                    (alt_rep.init.clone(), err(&alt)),
                    ("odometry_without_ba".to_string(), err(bases)),
                ]),
                rejected_edges: BTreeMap::from([
                    (rep.init.clone(), rep.rejected.len()),
                    (alt_rep.init.clone(), alt_rep.rejected.len()),
                ]),
            })
        }
        None => None,
    };
    let section = BaSection {
        optimise: rep,
        depth_check: checks,
        depth_contradicted: contradicted,
        depth_check_fragments: DepthCheckFragments { median_share, fragments: per_fragment, bent },
        init_comparison,
    };
    Ok((poses, section, problem))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_line_process_scale_follows_the_median_between_its_bounds() {
        assert_eq!(line_process_scale(0.05, 0.01), 0.05);
        assert!((line_process_scale(0.05, 0.026) - 0.078).abs() < 1e-12);
        // A majority of wrong closures (median metres) cannot widen it beyond 25 cm.
        assert_eq!(line_process_scale(0.05, 4.9), 0.25);
    }
}
