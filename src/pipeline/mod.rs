//! `matchfuse run`: all stages — synth (synthetic scenes) → ingest →
//! fragments → features → matching → bundle adjustment → global TSDF →
//! export and evaluation — each writing its outputs atomically. A stage
//! records a key (a hash of its config section, the keys of the stages it
//! reads and the code version of its format) beside its outputs; a re-run
//! skips every stage whose key is unchanged and whose outputs exist, so an
//! interrupted run resumes where it stopped.
//!
//! Outputs in the scene's output folder: `fragments/`, `features/`, and
//! (in `<output>/` for `run`, in `<output>/compare/<mode>/` for `compare`)
//! `pairs.json`, `fragments_optimised.log`, `ba.json`, `mesh.ply`,
//! `mesh.obj`, `preview.png`, `trajectory.log`, `trajectory.tum`,
//! `report.json`.

pub mod evaluate;
pub mod features;
pub mod matching;
pub mod optimise;

use crate::config::pipeline::MatchingMode;
use crate::config::{Scene, Source};
use crate::datasets::Dataset;
use crate::error::{Error, Result};
use crate::geometry::Pose;
use crate::io::trajectory::{log_to_trajectory, read_log, trajectory_to_log, write_log, write_tum, LogEntry, Stamped};
use crate::report::Report;
use crate::util::atomic::{write_bytes, write_file};
use indicatif::ParallelProgressIterator;
use matching::{FragmentInput, OverlapGrid, PairRecord};
use nalgebra::{Isometry3, Point3, Vector3};
use rayon::prelude::*;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Bumped when a stage's output format or algorithm changes.
const VERSION: &str = "matchfuse-stages-8";

/// FNV-1a over the parts, as hex.
pub fn stage_key(parts: &[&str]) -> String {
    fnv1a(parts.iter().chain(std::iter::once(&VERSION)).flat_map(|p| p.bytes().chain(std::iter::once(0xff))))
}

/// FNV-1a of raw bytes, as hex.
fn bytes_key(bytes: &[u8]) -> String {
    fnv1a(bytes.iter().copied())
}

fn fnv1a(bytes: impl Iterator<Item = u8>) -> String {
    let h = bytes.fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ b as u64).wrapping_mul(0x100_0000_01b3));
    format!("{h:016x}")
}

fn json<T: Serialize>(v: &T) -> String {
    serde_json::to_string(v).expect("config serialises")
}

/// Stage keys and their saved report sections under `<dir>/stages/`.
struct StageCache {
    dir: PathBuf,
}

impl StageCache {
    fn fresh(&self, name: &str, key: &str, outputs: &[PathBuf]) -> Option<serde_json::Value> {
        let k = std::fs::read_to_string(self.dir.join(format!("{name}.key"))).ok()?;
        if k.trim() != key || !outputs.iter().all(|p| p.exists()) {
            return None;
        }
        let s = std::fs::read_to_string(self.dir.join(format!("{name}.json"))).ok()?;
        serde_json::from_str(&s).ok()
    }

    fn mark(&self, name: &str, key: &str, section: &serde_json::Value) -> Result<()> {
        write_bytes(
            &self.dir.join(format!("{name}.json")),
            serde_json::to_string_pretty(section).expect("json").as_bytes(),
        )?;
        write_bytes(&self.dir.join(format!("{name}.key")), key.as_bytes())
    }
}

/// What a run produced.
pub struct RunSummary {
    pub report: Report,
    pub line: String,
    pub metrics: Metrics,
}

/// The figures `compare` tabulates.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Metrics {
    pub ate_rmse_m: Option<f64>,
    pub rpe_trans_m: Option<f64>,
    pub mesh_accuracy_median_m: Option<f64>,
    pub mesh_completeness: Option<f64>,
    pub registered_pairs: usize,
    pub candidate_pairs: usize,
    pub registration_recall: Option<f64>,
    pub seconds: f64,
}

/// Options of one run.
pub struct RunOptions {
    /// Where the matching and later stages write (default: the scene's output folder).
    pub result_dir: Option<PathBuf>,
    /// Override `matching.mode`.
    pub mode: Option<MatchingMode>,
    /// Kill switch for the resume test: stop with an error after this stage.
    pub stop_after: Option<String>,
}

fn stop_check(opts: &RunOptions, stage: &str) -> Result<()> {
    if opts.stop_after.as_deref() == Some(stage) {
        return Err(Error::Usage(format!("stopped after stage `{stage}` (--stop-after)")));
    }
    Ok(())
}

fn timed<T>(report: &mut Report, name: &str, skipped: bool, t: Instant, v: T) -> T {
    report.stage(name, t.elapsed().as_secs_f64());
    if skipped {
        eprintln!("{name}: up to date, skipped");
    }
    v
}

pub fn run(scene: &Scene, opts: &RunOptions) -> Result<RunSummary> {
    let t_all = Instant::now();
    let mut scene = scene.clone();
    if let Some(m) = opts.mode {
        scene.pipeline.matching.mode = m;
    }
    let scene = &scene;
    let result_dir = opts.result_dir.clone().unwrap_or_else(|| scene.output.clone());
    let mut runner = Runner {
        report: Report::new(&scene.name, &scene.file),
        opts,
        cache: StageCache { dir: scene.output.join("stages") },
        rcache: StageCache { dir: result_dir.join("stages") },
    };
    // What an interrupted earlier run left half-written is removed first.
    let swept = crate::util::atomic::sweep_stale(&scene.output, 3) + crate::util::atomic::sweep_stale(&result_dir, 3);
    if swept > 0 {
        eprintln!("removed {swept} temporary file(s) an interrupted run left in {}", scene.output.display());
    }
    synth_stage(&mut runner, scene)?;
    let ds = crate::stages::ingest::open_dataset(scene)?;
    runner.report.source = serde_json::to_value(ds.summary()).expect("json");
    let cx = Ctx {
        scene,
        ds: &ds,
        p: &scene.pipeline,
        mode: scene.pipeline.matching.mode,
        frag_dir: scene.output.join("fragments"),
        feat_dir: scene.output.join("features"),
        result_dir: &result_dir,
    };
    let key_ingest = ingest_stage(&mut runner, &cx)?;
    let (key_frag, n_frag, links_ok) = fragments_stage(&mut runner, &cx, &key_ingest)?;
    let (key_geo, key_col) = features_stage(&mut runner, &cx, &key_frag, n_frag)?;
    let (key_match, records) = matching_stage(&mut runner, &cx, &key_geo, &key_col, n_frag)?;
    let (key_ba, poses, ba) = ba_stage(&mut runner, &cx, &key_match, n_frag, &links_ok, &records)?;

    // Per-frame poses: world_from_fragment · fragment_from_frame.
    let mut frames: Vec<usize> = Vec::new();
    let mut frame_poses: Vec<Pose> = Vec::new();
    for (k, base) in poses.iter().enumerate() {
        let path = cx.frag_dir.join(format!("fragment_{k}.log"));
        let log = read_log(&path)?;
        for (e, local) in log.iter().zip(log_to_trajectory(&log, &path)?) {
            if frames.last().is_some_and(|&f| f >= e.i) {
                continue; // shared with the previous fragment
            }
            frames.push(e.i);
            frame_poses.push(base * local);
        }
    }

    // global TSDF and export
    let key_fuse = stage_key(&["fuse", &key_ba, &json(&cx.p.global), &json(&cx.p.ingest)]);
    let mesh_path = result_dir.join("mesh.ply");
    let fuse_section: serde_json::Value = runner
        .stage(Cache::Result.stage("fuse", &key_fuse, std::slice::from_ref(&mesh_path)), || {
            fuse_and_export(scene, &ds, &frames, &frame_poses, &result_dir)
        })?;
    runner.report.section("fuse", &fuse_section);

    let evaluated = Evaluated { key_ingest: &key_ingest, n_frag, records: &records, ba: &ba, frames: &frames };
    let mut summary = evaluate_stage(&mut runner, &cx, &evaluated, &frame_poses)?;
    summary.metrics.seconds = t_all.elapsed().as_secs_f64();
    runner.report.section("total_seconds", summary.metrics.seconds);
    std::fs::create_dir_all(&result_dir).map_err(|e| Error::io(&result_dir, e))?;
    let report_path = result_dir.join("report.json");
    runner.report.write(&report_path)?;
    let line = summary_line(scene, n_frag, frames.len(), &summary.metrics, &report_path, &ba.unconnected);
    Ok(RunSummary { report: runner.report, line, metrics: summary.metrics })
}

/// What every stage of one run reads: the scene, its dataset and folders.
struct Ctx<'a> {
    scene: &'a Scene,
    ds: &'a Dataset,
    p: &'a crate::config::PipelineConfig,
    mode: MatchingMode,
    frag_dir: PathBuf,
    feat_dir: PathBuf,
    result_dir: &'a Path,
}

/// Which stage cache: the scene's output (fragments and features, shared by
/// `compare`'s modes) or the result folder (matching onwards).
#[derive(Clone, Copy)]
enum Cache {
    Scene,
    Result,
}

/// Runs stages: skips a stage whose key and outputs are on disk, else
/// computes and records it; times every stage into the report and honours
/// `--stop-after`.
struct Runner<'a> {
    report: Report,
    opts: &'a RunOptions,
    cache: StageCache,
    rcache: StageCache,
}

/// One stage's identity: which cache, its name, key and the outputs that
/// must exist for it to count as done.
struct StageId<'k> {
    cache: Cache,
    name: &'k str,
    key: &'k str,
    outputs: &'k [PathBuf],
}

impl Cache {
    fn stage<'k>(self, name: &'k str, key: &'k str, outputs: &'k [PathBuf]) -> StageId<'k> {
        StageId { cache: self, name, key, outputs }
    }
}

impl Runner<'_> {
    /// A stage's section (as the cache holds it), skipping the work when
    /// fresh. The value handed on is always the one read from the section's
    /// JSON, so a fresh run and a resumed one see the same.
    fn stage<S: Serialize, H: serde::de::DeserializeOwned>(
        &mut self,
        id: StageId,
        compute: impl FnOnce() -> Result<S>,
    ) -> Result<H> {
        let t = Instant::now();
        let name = id.name;
        let (v, skipped) = self.cached(id, compute)?;
        timed(&mut self.report, name, skipped, t, ());
        stop_check(self.opts, name)?;
        Ok(v)
    }

    /// [`Runner::stage`] without the timing (for stages of several parts).
    fn cached<S: Serialize, H: serde::de::DeserializeOwned>(
        &mut self,
        id: StageId,
        compute: impl FnOnce() -> Result<S>,
    ) -> Result<(H, bool)> {
        let c = match id.cache {
            Cache::Scene => &self.cache,
            Cache::Result => &self.rcache,
        };
        if let Some(h) = c.fresh(id.name, id.key, id.outputs).and_then(|v| serde_json::from_value(v).ok()) {
            return Ok((h, true));
        }
        let v = serde_json::to_value(compute()?).expect("sections serialise");
        c.mark(id.name, id.key, &v)?;
        let h = serde_json::from_value(v)
            .map_err(|e| Error::Internal(format!("stage {}: its section does not read back: {e}", id.name)))?;
        Ok((h, false))
    }
}

fn synth_stage(runner: &mut Runner, scene: &Scene) -> Result<()> {
    if let Source::Synthetic { spec, dir } = &scene.source {
        let t = Instant::now();
        if let Some(s) = crate::synth::ensure(spec, dir)? {
            eprintln!(
                "synth: {} frames in {:.1} s ({:.1} frames/s) -> {}",
                s.frames,
                s.seconds,
                s.frames_per_second,
                dir.display()
            );
            runner.report.section("synth", &s);
        }
        runner.report.stage("synth", t.elapsed().as_secs_f64());
    }
    Ok(())
}

/// The ingest stage's section: frame count, depth statistics, the summary.
#[derive(Serialize, serde::Deserialize)]
struct IngestSection {
    depth: crate::stages::ingest::DepthStats,
    frames: usize,
    ingest: crate::stages::ingest::IngestSummary,
}

/// Returns the stage key.
fn ingest_stage(runner: &mut Runner, cx: &Ctx) -> Result<String> {
    let ds = cx.ds;
    let data_id = format!("{}|{}|{}|{:?}", ds.root.display(), ds.len(), ds.layout.name(), ds.intrinsics.as_array());
    let key = stage_key(&["ingest", &data_id, &json(&cx.p.ingest)]);
    let s: IngestSection = runner.stage(Cache::Scene.stage("ingest", &key, &[]), || {
        let ing = crate::stages::ingest::run(cx.scene, ds)?;
        Ok(IngestSection { depth: ing.depth.clone(), frames: ing.frames, ingest: ing })
    })?;
    runner.report.section("frames", s.frames);
    runner.report.section("depth", &s.depth);
    runner.report.section("ingest", &s.ingest);
    Ok(key)
}

/// What later stages read of the fragments section.
#[derive(serde::Deserialize)]
struct FragmentLinks {
    fragments: Vec<FragmentLink>,
}

#[derive(serde::Deserialize)]
struct FragmentLink {
    link_ok: Option<bool>,
}

/// Returns the stage key, the number of fragments and which odometry links held.
fn fragments_stage(runner: &mut Runner, cx: &Ctx, key_ingest: &str) -> Result<(String, usize, Vec<bool>)> {
    let p = cx.p;
    let key = stage_key(&[
        "fragments",
        key_ingest,
        &json(&p.fragment),
        &json(&p.tsdf),
        &json(&p.tracking),
        &format!("{:?}", cx.scene.frames),
    ]);
    let section: serde_json::Value =
        runner.stage(Cache::Scene.stage("fragments", &key, &[cx.frag_dir.join("fragments.log")]), || {
            let fr = crate::stages::fragments::run(cx.scene, cx.ds)?;
            for l in crate::stages::fragments::summary_lines(&fr) {
                eprintln!("{l}");
            }
            Ok(fr)
        })?;
    let links: FragmentLinks =
        serde_json::from_value(section.clone()).map_err(|e| Error::Internal(format!("fragments section: {e}")))?;
    runner.report.section("fragments", &section);
    let links_ok = links.fragments.iter().map(|f| f.link_ok.unwrap_or(true)).collect();
    Ok((key, links.fragments.len(), links_ok))
}

/// Returns the geometry and colour feature keys.
fn features_stage(runner: &mut Runner, cx: &Ctx, key_frag: &str, n_frag: usize) -> Result<(String, String)> {
    let (p, mode, scene) = (cx.p, cx.mode, cx.scene);
    let t = Instant::now();
    // The descriptor weights' content is part of the key (a new shipped
    // model, or a weights file rewritten in place, recomputes features).
    let net = if mode.geometry() { Some(load_network(scene)?) } else { None };
    let net_id = net.as_ref().map(|n| bytes_key(&crate::nn::weights::to_bytes(n))).unwrap_or_default();
    let key_geo = stage_key(&["features-geometry", key_frag, &json(&p.features), &net_id]);
    let key_col = stage_key(&["features-colour", key_frag, &json(&p.colour)]);
    let mut section = serde_json::Map::new();
    let mut skipped = true;
    if let Some(net) = &net {
        let outs: Vec<PathBuf> = (0..n_frag).map(|k| features::geometry_path(&cx.feat_dir, k)).collect();
        let (v, s): (serde_json::Value, bool) =
            runner.cached(Cache::Scene.stage("features-geometry", &key_geo, &outs), || {
                let bases = read_bases(&cx.frag_dir)?;
                let pb = crate::util::progress_bar(n_frag as u64, "geometry");
                let secs: Vec<f64> = (0..n_frag)
                    .map(|k| {
                        let orientation = if p.features.common_orientation {
                            (bases[0].inverse() * bases[k]).rotation
                        } else {
                            nalgebra::UnitQuaternion::identity()
                        };
                        let (f, s) = features::geometry(scene, &cx.frag_dir, k, net, &orientation)?;
                        features::write(&outs[k], &f)?;
                        pb.inc(1);
                        Ok(s)
                    })
                    .collect::<Result<_>>()?;
                pb.finish_and_clear();
                Ok(serde_json::json!({
                    "descriptor": p.features.descriptor, "keypoints": p.features.keypoints,
                    "seconds_per_fragment": secs,
                }))
            })?;
        skipped &= s;
        section.insert("geometry".into(), v);
    }
    if mode.colour() {
        let outs: Vec<PathBuf> = (0..n_frag).map(|k| features::colour_path(&cx.feat_dir, k)).collect();
        let (v, s): (serde_json::Value, bool) =
            runner.cached(Cache::Scene.stage("features-colour", &key_col, &outs), || {
                let pb = crate::util::progress_bar(n_frag as u64, "colour");
                let res: Vec<(usize, f64)> = (0..n_frag)
                    .into_par_iter()
                    .progress_with(pb.clone())
                    .map(|k| {
                        let (f, s) = features::colour(scene, cx.ds, &cx.frag_dir, k)?;
                        features::write(&outs[k], &f)?;
                        Ok((f.len(), s))
                    })
                    .collect::<Result<_>>()?;
                pb.finish_and_clear();
                Ok(serde_json::json!({
                    "features_per_fragment": res.iter().map(|r| r.0).collect::<Vec<_>>(),
                    "seconds_per_fragment": res.iter().map(|r| r.1).collect::<Vec<_>>(),
                }))
            })?;
        skipped &= s;
        section.insert("colour".into(), v);
    }
    timed(&mut runner.report, "features", skipped, t, ());
    runner.report.section("features", &section);
    stop_check(runner.opts, "features")?;
    Ok((key_geo, key_col))
}

/// A fragment's features of the run's modalities.
fn load_features(
    cx: &Ctx,
    k: usize,
) -> Result<(Option<features::FragmentFeatures>, Option<features::FragmentFeatures>)> {
    let g = if cx.mode.geometry() { Some(features::read(&features::geometry_path(&cx.feat_dir, k))?) } else { None };
    let c = if cx.mode.colour() { Some(features::read(&features::colour_path(&cx.feat_dir, k))?) } else { None };
    Ok((g, c))
}

/// Returns the stage key and the pair records (as `pairs.json` holds them).
fn matching_stage(
    runner: &mut Runner,
    cx: &Ctx,
    key_geo: &str,
    key_col: &str,
    n_frag: usize,
) -> Result<(String, Vec<PairRecord>)> {
    let (p, mode) = (cx.p, cx.mode);
    let pairs_path = cx.result_dir.join("pairs.json");
    let key = stage_key(&[
        "matching",
        if mode.geometry() { key_geo } else { "" },
        if mode.colour() { key_col } else { "" },
        &json(&p.matching),
        &format!("{}", p.colour.ratio),
    ]);
    let section: serde_json::Value =
        runner.stage(Cache::Result.stage("matching", &key, std::slice::from_ref(&pairs_path)), || {
            let inputs: Vec<FragmentInput> = (0..n_frag)
                .into_par_iter()
                .map(|k| {
                    let (g, c) = load_features(cx, k)?;
                    let cloud = features::read_cloud(&cx.frag_dir, k)?;
                    let path = cx.frag_dir.join(format!("cloud_bin_{k}.ply"));
                    let surface = crate::registration::pair::Surface::of_file(&cloud, &path, None)?;
                    Ok(FragmentInput { geometry: g, colour: c, surface })
                })
                .collect::<Result<_>>()?;
            let t_ret = Instant::now();
            let ratio = p.colour.ratio as f32;
            let cands = matching::candidates(&inputs, &p.matching, ratio);
            let retrieval_seconds = t_ret.elapsed().as_secs_f64();
            let pb = crate::util::progress_bar(cands.len() as u64, "pairs");
            let recs: Vec<PairRecord> = cands
                .par_iter()
                .progress_with(pb.clone())
                .map(|&(a, b, s)| matching::register_pair(&inputs[a], &inputs[b], (a, b, s), mode, &p.matching, ratio))
                .collect();
            pb.finish_and_clear();
            write_bytes(&pairs_path, serde_json::to_string(&recs).expect("json").as_bytes())?;
            let verified = recs.iter().filter(|r| r.verified).count();
            Ok(serde_json::json!({
                "mode": mode.name(),
                "fragments": n_frag,
                "all_pairs": n_frag * n_frag.saturating_sub(1) / 2,
                "candidate_pairs": recs.len(),
                "verified_pairs": verified,
                "verified_by": {
                    "geometry": recs.iter().filter(|r| r.geometry.as_ref().is_some_and(|g| g.verified)).count(),
                    "colour": recs.iter().filter(|r| r.colour.as_ref().is_some_and(|g| g.verified)).count(),
                    "conflicts": recs.iter().filter(|r| r.kept.is_conflict()).count(),
                },
                "correspondences": recs.iter().map(|r| r.correspondences.len()).sum::<usize>(),
                "retrieval_seconds": retrieval_seconds,
                "seconds_per_pair": recs.iter().map(|r| r.seconds).sum::<f64>() / recs.len().max(1) as f64,
            }))
        })?;
    runner.report.section("matching", &section);
    // Read back, as a resumed run does.
    Ok((key, read_pairs(&pairs_path)?))
}

/// What later stages read of the BA section.
#[derive(serde::Deserialize)]
struct BaHandoff {
    rejected: Vec<PairRef>,
    line_process: Option<SwitchedOff>,
    unconnected: Vec<usize>,
}

#[derive(serde::Deserialize)]
struct SwitchedOff {
    switched_off: Vec<PairRef>,
}

#[derive(serde::Deserialize)]
struct PairRef {
    a: usize,
    b: usize,
}

impl BaHandoff {
    fn rejected(&self) -> Vec<[usize; 2]> {
        self.rejected.iter().map(|e| [e.a, e.b]).collect()
    }
    fn switched_off(&self) -> Vec<[usize; 2]> {
        self.line_process.iter().flat_map(|l| &l.switched_off).map(|e| [e.a, e.b]).collect()
    }
}

/// Returns the stage key, the optimised fragment poses (as
/// `fragments_optimised.log` holds them) and what evaluation reads of BA.
fn ba_stage(
    runner: &mut Runner,
    cx: &Ctx,
    key_match: &str,
    n_frag: usize,
    links_ok: &[bool],
    records: &[PairRecord],
) -> Result<(String, Vec<Pose>, BaHandoff)> {
    let p = cx.p;
    // Odometry: the fragment stage's chained bases and links.
    let bases = read_bases(&cx.frag_dir)?;
    let links: Vec<optimise::Link> = (0..n_frag.saturating_sub(1))
        .map(|k| optimise::Link {
            relative: bases[k].inverse() * bases[k + 1],
            ok: links_ok.get(k).copied().unwrap_or(true),
        })
        .collect();
    let opt_path = cx.result_dir.join("fragments_optimised.log");
    let key = stage_key(&["ba", key_match, &json(&p.ba)]);
    let section: serde_json::Value = runner
        .stage(Cache::Result.stage("ba", &key, std::slice::from_ref(&opt_path)), || {
            bundle_adjust(cx, n_frag, records, &bases, &links, &opt_path)
        })?;
    let handoff: BaHandoff =
        serde_json::from_value(section.clone()).map_err(|e| Error::Internal(format!("ba section: {e}")))?;
    runner.report.section("ba", &section);
    let poses = log_to_trajectory(&read_log(&opt_path)?, &opt_path)?;
    Ok((key, poses, handoff))
}

/// Optimise, write `fragments_optimised.log`, `ba_problem.txt`, `ba.json`,
/// and return the section.
fn bundle_adjust(
    cx: &Ctx,
    n_frag: usize,
    records: &[PairRecord],
    bases: &[Pose],
    links: &[optimise::Link],
    opt_path: &Path,
) -> Result<serde_json::Value> {
    let p = cx.p;
    let loaded: Vec<(Option<features::FragmentFeatures>, Option<features::FragmentFeatures>)> =
        (0..n_frag).map(|k| load_features(cx, k)).collect::<Result<_>>()?;
    let frags: Vec<optimise::FragmentObs> =
        loaded.iter().map(|(g, c)| optimise::FragmentObs { sources: [g.as_ref(), c.as_ref()] }).collect();
    let (poses, rep) = optimise::optimise(&frags, records, bases, links, &p.ba).map_err(Error::Internal)?;
    // The problem itself, for tools/bench_ba.
    let problem = optimise::final_problem(&frags, records, bases, links, &p.ba, &rep).map_err(Error::Internal)?;
    let params = crate::ba::BaParams::from_config(&p.ba);
    let bp = cx.result_dir.join("ba_problem.txt");
    write_file(&bp, |w| crate::ba::write_text(&problem, &params, w).map_err(|e| Error::io(&bp, e)))?;
    let mut v = serde_json::to_value(&rep).expect("json");
    // BA from the other start, for comparison, when the truth can say which is better.
    if let Some(truth) = fragment_truth(cx.ds, &cx.frag_dir, n_frag)? {
        let mut other = p.ba.clone();
        other.init = match p.ba.init {
            crate::config::pipeline::BaInit::Global => crate::config::pipeline::BaInit::Odometry,
            crate::config::pipeline::BaInit::Odometry => crate::config::pipeline::BaInit::Global,
        };
        let (alt, alt_rep) = optimise::optimise(&frags, records, bases, links, &other).map_err(Error::Internal)?;
        let err = |ps: &[Pose]| evaluate::trajectory_error(ps, &truth).map(|e| e.ate_rmse_m);
        v["init_comparison"] = serde_json::json!({
            "fragment_ate_rmse_m": { rep.init.clone(): err(&poses), alt_rep.init.clone(): err(&alt),
                                     "odometry_without_ba": err(bases) },
            "rejected_edges": { rep.init.clone(): rep.rejected.len(), alt_rep.init.clone(): alt_rep.rejected.len() },
        });
    }
    write_file(opt_path, |w| write_log(w, &trajectory_to_log(&poses)).map_err(|e| Error::io(opt_path, e)))?;
    write_bytes(&cx.result_dir.join("ba.json"), serde_json::to_string_pretty(&v).expect("json").as_bytes())?;
    if let Some(l) = &rep.line_process {
        let off: Vec<String> = l.switched_off.iter().map(|e| format!("({}, {})", e.a, e.b)).collect();
        eprintln!(
            "line process: {} of {} pair edges switched off{}",
            off.len(),
            l.pair_edges,
            if off.is_empty() { String::new() } else { format!(": {}", off.join(" ")) }
        );
    }
    if let Some(r) = rep.rounds.last() {
        eprintln!(
            "ba: {} poses, {} landmarks, {} observations; cost {:.4e} -> {:.4e} in {} iterations ({}), {} edges rejected",
            r.poses, r.landmarks, r.observations, r.initial_cost, r.final_cost, r.iterations, r.termination, rep.rejected.len()
        );
    }
    Ok(v)
}

/// What the evaluation reads of the earlier stages.
struct Evaluated<'a> {
    key_ingest: &'a str,
    n_frag: usize,
    records: &'a [PairRecord],
    ba: &'a BaHandoff,
    frames: &'a [usize],
}

struct Evaluation {
    metrics: Metrics,
}

/// Trajectory, mesh and registration against whatever truth the dataset
/// has (always recomputed: cheap, and reads only outputs).
fn evaluate_stage(runner: &mut Runner, cx: &Ctx, e: &Evaluated, frame_poses: &[Pose]) -> Result<Evaluation> {
    let t = Instant::now();
    let (ds, frames) = (cx.ds, e.frames);
    let mut metrics = Metrics {
        registered_pairs: e.records.iter().filter(|r| r.verified).count(),
        candidate_pairs: e.records.len(),
        ..Default::default()
    };
    let truth = given_poses(ds, frames)?;
    let traj = truth.as_ref().and_then(|t| evaluate::trajectory_error(frame_poses, t));
    metrics.ate_rmse_m = traj.as_ref().map(|t| t.ate_rmse_m);
    metrics.rpe_trans_m = traj.as_ref().map(|t| t.rpe_trans_m);
    runner.report.section(
        "trajectory",
        serde_json::json!({
            "frames": frames.len(),
            "ate_rmse_m": metrics.ate_rmse_m,
            "rpe_trans_m": metrics.rpe_trans_m,
            "detail": traj,
        }),
    );
    let mesh_path = cx.result_dir.join("mesh.ply");
    let gt_mesh_path = ds.root.join("gt_mesh.ply");
    let mesh_err = if gt_mesh_path.exists() {
        let truth_mesh = read_mesh_file(&gt_mesh_path)?;
        let est = read_mesh_file(&mesh_path)?;
        let seen = SeenTest::new(ds, frames, 10)?;
        evaluate::mesh_error(&est, &truth_mesh, 0.02, |p| seen.seen(p))
    } else if let Some(truth) = truth.as_ref() {
        let reference = reference_mesh(runner, cx, e.key_ingest, frames, truth)?;
        // Real data: ours moved onto the mesh of the dataset's poses by the poses' alignment.
        let align = evaluate::pose_alignment(frame_poses, truth).expect("poses of the same frames");
        let mut est = read_mesh_file(&mesh_path)?;
        for v in &mut est.vertices {
            let q = align * nalgebra::Point3::new(v[0] as f64, v[1] as f64, v[2] as f64);
            *v = [q.x as f32, q.y as f32, q.z as f32];
        }
        evaluate::mesh_error(&est, &reference, 0.02, |_| true)
    } else {
        None
    };
    metrics.mesh_accuracy_median_m = mesh_err.as_ref().map(|m| m.accuracy_median_m);
    metrics.mesh_completeness = mesh_err.as_ref().map(|m| m.completeness);
    runner.report.section(
        "mesh",
        serde_json::json!({
            "path": mesh_path.display().to_string(),
            "reference": if gt_mesh_path.exists() { "gt_mesh.ply" } else if truth.is_some() { "fused from the dataset's poses" } else { "none" },
            "accuracy_median_m": metrics.mesh_accuracy_median_m,
            "completeness": metrics.mesh_completeness,
            "detail": mesh_err,
        }),
    );
    let recall = registration_recall(ds, &cx.frag_dir, e.n_frag, e.records, &e.ba.rejected(), &e.ba.switched_off())?;
    metrics.registration_recall = recall.as_ref().map(|r| r.recall);
    runner.report.section(
        "registration",
        serde_json::json!({
            "recall": metrics.registration_recall,
            "candidate_pairs": metrics.candidate_pairs,
            "registered_pairs": metrics.registered_pairs,
            "detail": recall,
        }),
    );
    runner.report.stage("evaluate", t.elapsed().as_secs_f64());
    Ok(Evaluation { metrics })
}

/// The mesh fused from the dataset's poses (the reference on real data),
/// cached once per dataset, frames and fusion settings.
fn reference_mesh(
    runner: &mut Runner,
    cx: &Ctx,
    key_ingest: &str,
    frames: &[usize],
    truth: &[Pose],
) -> Result<crate::io::ply::Mesh> {
    let ref_path = cx.result_dir.join("mesh_given_poses.ply");
    let frame_list: Vec<String> = frames.iter().map(|f| f.to_string()).collect();
    let key = stage_key(&["reference-mesh", key_ingest, &frame_list.join(","), &json(&cx.p.global), &json(&cx.p.tsdf)]);
    let _: (serde_json::Value, bool) =
        runner.cached(Cache::Result.stage("reference-mesh", &key, std::slice::from_ref(&ref_path)), || {
            let (vol, _, _) = fuse_global(cx.scene, cx.ds, frames, truth, "reference mesh")?;
            let m = crate::tsdf::marching_cubes::extract_checked(&vol)?;
            crate::stages::fuse::write_mesh_file(&ref_path, &m)?;
            Ok(serde_json::json!({ "path": ref_path.display().to_string() }))
        })?;
    read_mesh_file(&ref_path)
}

/// The run's one-line summary.
fn summary_line(
    scene: &Scene,
    n_frag: usize,
    frames: usize,
    metrics: &Metrics,
    report_path: &Path,
    unconnected: &[usize],
) -> String {
    let fmt_cm = |v: Option<f64>| v.map_or("n/a".to_string(), |x| format!("{:.2} cm", 100.0 * x));
    let mut line = format!(
        "{} [{}]: {} frames, {} fragments, {}/{} pairs registered; ATE {}, RPE {}, mesh accuracy (median) {}, completeness {}; {:.1} s; {}",
        scene.name,
        scene.pipeline.matching.mode.name(),
        frames,
        n_frag,
        metrics.registered_pairs,
        metrics.candidate_pairs,
        fmt_cm(metrics.ate_rmse_m),
        fmt_cm(metrics.rpe_trans_m),
        fmt_cm(metrics.mesh_accuracy_median_m),
        metrics.mesh_completeness.map_or("n/a".to_string(), |c| format!("{:.0}%", 100.0 * c)),
        metrics.seconds,
        report_path.display()
    );
    if !unconnected.is_empty() {
        line.push_str(&format!(
            "; fragments {unconnected:?} are linked to fragment 0 by no verified pair or odometry (placed by chaining: the trajectory error across them is not meaningful)"
        ));
    }
    if let (Some(a), Some(m)) = (metrics.ate_rmse_m, metrics.mesh_accuracy_median_m) {
        let ok = a <= 0.02 && m <= 0.01;
        line.push_str(if ok {
            " — ATE ≤ 2 cm and accuracy ≤ 1 cm: met"
        } else {
            " — ATE ≤ 2 cm and accuracy ≤ 1 cm: NOT met"
        });
    }
    line
}

fn load_network(scene: &Scene) -> Result<crate::nn::Network> {
    let w = &scene.pipeline.features.weights;
    if w.is_empty() {
        crate::nn::shipped()
    } else {
        let base = scene.pipeline_file.parent().map(Path::to_path_buf).unwrap_or_default();
        crate::nn::weights::load(&base.join(w))
    }
}

fn read_bases(frag_dir: &Path) -> Result<Vec<Pose>> {
    let path = frag_dir.join("fragments.log");
    log_to_trajectory(&read_log(&path)?, &path)
}

/// The dataset's poses of `frames` (read without decoding the images), or
/// None when the dataset has no poses or some frame lacks one.
fn given_poses(ds: &Dataset, frames: &[usize]) -> Result<Option<Vec<Pose>>> {
    if !ds.has_poses() {
        return Ok(None);
    }
    frames.iter().map(|&i| ds.pose(i)).collect()
}

fn read_pairs(path: &Path) -> Result<Vec<PairRecord>> {
    let s = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    serde_json::from_str(&s).map_err(|e| Error::input(path, format!("pairs: {e}")))
}

fn read_mesh_file(path: &Path) -> Result<crate::io::ply::Mesh> {
    let b = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    crate::io::ply::read_mesh(&b).map_err(|e| Error::input(path, e))
}

/// True world_from_fragment of each fragment (its first frame's given pose).
fn fragment_truth(ds: &Dataset, frag_dir: &Path, n: usize) -> Result<Option<Vec<Pose>>> {
    let mut firsts = Vec::with_capacity(n);
    for k in 0..n {
        let path = frag_dir.join(format!("fragment_{k}.log"));
        firsts.push(read_log(&path)?.first().ok_or_else(|| Error::input(&path, "empty"))?.i);
    }
    given_poses(ds, &firsts)
}

#[derive(Debug, Clone, Serialize)]
pub struct RecallReport {
    /// Non-consecutive pairs whose true overlap is ≥ 30 %.
    pub true_pairs: usize,
    pub registered: usize,
    pub recall: f64,
    /// Verified pairs whose transform is > 0.2 m RMS from the truth.
    pub wrong: usize,
    /// Those pairs, `[a, b]`.
    pub wrong_pairs: Vec<[usize; 2]>,
    /// Wrong pairs kept in the final map (neither switched off by the line
    /// process nor rejected by BA): these bend the map.
    pub wrong_kept_by_ba: usize,
    /// Wrong pairs the line process switched off.
    pub wrong_switched_off: usize,
    /// Correct verified pairs (≤ 0.2 m RMS from the truth) it switched off.
    pub correct_switched_off: usize,
    /// Wrong pairs BA rejected.
    pub wrong_rejected_by_ba: usize,
}

/// Registration recall of the verified pairs against the true fragment poses
/// (Choi et al.'s rule: RMS error over the fragment's points ≤ 0.2 m; pairs
/// with j − i > 1 and true overlap ≥ 30 %).
fn registration_recall(
    ds: &Dataset,
    frag_dir: &Path,
    n: usize,
    records: &[PairRecord],
    ba_rejected: &[[usize; 2]],
    switched_off: &[[usize; 2]],
) -> Result<Option<RecallReport>> {
    let Some(truth) = fragment_truth(ds, frag_dir, n)? else { return Ok(None) };
    let grids: Vec<(OverlapGrid, Vec<Vector3<f64>>)> = (0..n)
        .into_par_iter()
        .map(|k| {
            let c = features::read_cloud(frag_dir, k)?;
            let sample: Vec<Vector3<f64>> = c
                .iter()
                .step_by((c.len() / 2000).max(1))
                .map(|p| Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64))
                .collect();
            Ok((OverlapGrid::new(&c), sample))
        })
        .collect::<Result<_>>()?;
    let (mut true_pairs, mut registered, mut wrong) = (0, 0, 0);
    for a in 0..n {
        for b in a + 2..n {
            let t = truth[a].inverse() * truth[b];
            if grids[a].0.overlap(&grids[b].0, &t) < 0.3 {
                continue;
            }
            true_pairs += 1;
            if let Some(r) = records.iter().find(|r| r.a == a && r.b == b && r.verified) {
                if rms(&matching::from_array(&r.transform), &t, &grids[b].1) <= 0.2 {
                    registered += 1;
                }
            }
        }
    }
    let mut wrong_pairs = Vec::new();
    let mut correct_switched_off = 0;
    for r in records.iter().filter(|r| r.verified) {
        let t = truth[r.a].inverse() * truth[r.b];
        if rms(&matching::from_array(&r.transform), &t, &grids[r.b].1) > 0.2 {
            wrong += 1;
            wrong_pairs.push([r.a, r.b]);
        } else if switched_off.contains(&[r.a, r.b]) {
            correct_switched_off += 1;
        }
    }
    let wrong_kept_by_ba = wrong_pairs.iter().filter(|p| !ba_rejected.contains(p) && !switched_off.contains(p)).count();
    let wrong_switched_off = wrong_pairs.iter().filter(|p| switched_off.contains(p)).count();
    let wrong_rejected_by_ba = wrong_pairs.iter().filter(|p| ba_rejected.contains(p)).count();
    Ok(Some(RecallReport {
        true_pairs,
        registered,
        recall: registered as f64 / true_pairs.max(1) as f64,
        wrong,
        wrong_pairs,
        wrong_kept_by_ba,
        wrong_switched_off,
        correct_switched_off,
        wrong_rejected_by_ba,
    }))
}

fn rms(a: &Isometry3<f64>, b: &Isometry3<f64>, pts: &[Vector3<f64>]) -> f64 {
    if pts.is_empty() {
        return 0.0;
    }
    (pts.iter().map(|p| ((a * Point3::from(*p)) - (b * Point3::from(*p))).norm_squared()).sum::<f64>()
        / pts.len() as f64)
        .sqrt()
}

/// Whether a true-surface point was seen: it projects into one of a subset
/// of frames (given poses) where that frame's depth agrees within 3 cm.
struct SeenTest {
    views: Vec<(Pose, Vec<f32>)>,
    k: crate::geometry::Intrinsics,
}

impl SeenTest {
    fn new(ds: &Dataset, frames: &[usize], every: usize) -> Result<Self> {
        let mut views = Vec::new();
        for &i in frames.iter().step_by(every.max(1)) {
            let f = ds.read_frame(i)?;
            if let Some(p) = f.world_from_camera {
                views.push((p.inverse(), f.depth_m));
            }
        }
        Ok(SeenTest { views, k: ds.intrinsics })
    }

    fn seen(&self, p: &Vector3<f64>) -> bool {
        self.views.iter().any(|(cam_from_world, depth)| {
            let q = (cam_from_world * Point3::from(*p)).coords;
            if q.z <= 0.1 {
                return false;
            }
            let Some((u, v)) = self.k.project(&q) else { return false };
            let Some(idx) = self.k.pixel_index(u, v) else { return false };
            let d = depth[idx] as f64;
            d > 0.0 && (d - q.z).abs() < 0.03
        })
    }
}

/// Integrate every frame with its final pose into one TSDF; write the mesh
/// (binary PLY with colours, and OBJ), a PNG preview, and the trajectory
/// as `.log` and TUM text.
/// The global TSDF of every `frame_step`-th frame at its pose, and how many frames it fused.
fn fuse_global(
    scene: &Scene,
    ds: &Dataset,
    frames: &[usize],
    poses: &[Pose],
    label: &str,
) -> Result<(crate::tsdf::TsdfVolume, crate::stages::fuse::FuseStats, usize)> {
    let g = &scene.pipeline.global;
    let mut tsdf_cfg = scene.pipeline.tsdf.clone();
    tsdf_cfg.voxel_size_m = g.voxel_size_m;
    tsdf_cfg.truncation_m = g.truncation_m;
    let params = crate::tsdf::TsdfParams::from_config(&tsdf_cfg, &scene.pipeline.ingest);
    let sel: Vec<usize> = (0..frames.len()).step_by(g.frame_step).collect();
    let f_sel: Vec<usize> = sel.iter().map(|&i| frames[i]).collect();
    let p_sel: Vec<Pose> = sel.iter().map(|&i| poses[i]).collect();
    let pb = crate::util::progress_bar(f_sel.len() as u64, label);
    let (vol, stats) = crate::stages::fuse::fuse_frames(ds, &f_sel, &p_sel, params, Some(&pb))?;
    pb.finish_and_clear();
    Ok((vol, stats, f_sel.len()))
}

fn fuse_and_export(
    scene: &Scene,
    ds: &Dataset,
    frames: &[usize],
    poses: &[Pose],
    dir: &Path,
) -> Result<serde_json::Value> {
    let g = &scene.pipeline.global;
    let (vol, stats, fused) = fuse_global(scene, ds, frames, poses, "fuse")?;
    let t = Instant::now();
    let mesh = crate::tsdf::marching_cubes::extract_checked(&vol)?;
    let mc_seconds = t.elapsed().as_secs_f64();
    crate::stages::fuse::write_mesh_file(&dir.join("mesh.ply"), &mesh)?;
    crate::stages::fuse::write_mesh_file(&dir.join("mesh.obj"), &mesh)?;
    let up = crate::stages::fuse::up_from_poses(poses);
    crate::stages::fuse::write_preview(&dir.join("preview.png"), &vol, &mesh, up)?;
    let entries: Vec<LogEntry> =
        frames.iter().zip(poses).map(|(&i, p)| LogEntry { i, j: i, n: ds.len(), matrix: p.to_homogeneous() }).collect();
    let lp = dir.join("trajectory.log");
    write_file(&lp, |w| write_log(w, &entries).map_err(|e| Error::io(&lp, e)))?;
    let stamped: Vec<Stamped> = frames
        .iter()
        .zip(poses)
        .map(|(&i, p)| Stamped { timestamp: ds.frames[i].timestamp.unwrap_or(i as f64 / 30.0), pose: *p })
        .collect();
    let tp = dir.join("trajectory.tum");
    write_file(&tp, |w| write_tum(w, &stamped).map_err(|e| Error::io(&tp, e)))?;
    Ok(serde_json::json!({
        "frames": fused,
        "voxel_size_m": g.voxel_size_m,
        "truncation_m": g.truncation_m,
        "mesh_vertices": mesh.vertices.len(),
        "mesh_triangles": mesh.triangles.len(),
        "marching_cubes_seconds": mc_seconds,
        "integrate": stats,
        "outputs": ["mesh.ply", "mesh.obj", "preview.png", "trajectory.log", "trajectory.tum"],
    }))
}
