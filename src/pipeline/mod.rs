//! `matchfuse run`: all stages — synth (synthetic scenes) → ingest →
//! fragments → features → matching → bundle adjustment → frame refinement
//! against the global model → global TSDF →
//! export and evaluation — each writing its outputs atomically. A stage
//! records a key (a hash of its config section, the keys of the stages it
//! reads and the code version of its format) beside its outputs; a re-run
//! skips every stage whose key is unchanged and whose outputs exist, so an
//! interrupted run resumes where it stopped.
//!
//! Outputs in the scene's output folder: `fragments/`, `features/`, and
//! (in `<output>/` for `run`, in `<output>/compare/<mode>/` for `compare`)
//! `pairs.json`, `fragments_optimised.log`, `ba.json`, `frames_refined.log`, `mesh.ply`,
//! `mesh.obj`, `preview.png`, `trajectory.log`, `trajectory.tum`,
//! `report.json`.

use crate::report::Report;
use crate::stages::evaluate::evaluate_stage;
pub use crate::stages::evaluate::Metrics;
use crate::stages::features::{features_stage, features_unit};
use crate::stages::fragments::{fragment_unit, fragments_stage};
use crate::stages::fuse::{chunk_unit, chunks_unit, fuse_stage};
use crate::stages::ingest::{colour_stage, ingest_stage, synth_stage};
use crate::stages::matching::{matching_stage, matching_unit, pairs_unit};
use crate::stages::optimise::ba_stage;
use crate::stages::refine::refine_stage;
pub use crate::stages::runner::StopAfter;
use crate::stages::runner::{Ctx, Runner, StageCache};
use matchfuse::config::pipeline::MatchingMode;
use matchfuse::config::Scene;
use matchfuse::error::{Error, Result};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What a run produced.
pub struct RunSummary {
    pub report: Report,
    pub line: String,
    pub metrics: Metrics,
    /// The pieces of `report.html`.
    pub page: crate::page::PageParts,
}

pub mod units;

use units::Unit;

/// Options of one run.
#[derive(Default)]
pub struct RunOptions {
    /// Where the matching and later stages write (default: the scene's output folder).
    pub result_dir: Option<PathBuf>,
    /// Override `matching.mode`.
    pub mode: Option<MatchingMode>,
    /// Kill switch for the resume test: stop with an error after this stage.
    pub stop_after: Option<StopAfter>,
}

pub fn run(scene: &Scene, opts: &RunOptions) -> Result<RunSummary> {
    match drive(scene, opts, None)? {
        Driven::Finished(s) => Ok(*s),
        Driven::Unit(_) => Err(Error::Internal("a run without a unit stopped at one".into())),
    }
}

/// Run one workflow unit (`matchfuse stage`): the stages before it as `run`
/// does them (a workflow has made them fresh), then the unit; returns what
/// it did.
pub fn unit(scene: &Scene, unit: &Unit) -> Result<String> {
    match drive(scene, &RunOptions::default(), Some(unit))? {
        Driven::Unit(line) => Ok(line),
        Driven::Finished(_) => Err(Error::Internal(format!("unit {} ran to the end", unit.name()))),
    }
}

/// Where `drive` stopped.
enum Driven {
    Unit(String),
    Finished(Box<RunSummary>),
}

/// The stages in order; with `unit`, up to that unit, which is done instead
/// of the rest.
fn drive(scene: &Scene, opts: &RunOptions, unit: Option<&Unit>) -> Result<Driven> {
    let t_all = Instant::now();
    let mut scene = scene.clone();
    if let Some(m) = opts.mode {
        scene.pipeline.matching.mode = m;
    }
    let scene = &scene;
    let result_dir = opts.result_dir.clone().unwrap_or_else(|| scene.output.clone());
    let mut runner = Runner {
        report: Report::new(&scene.name, &scene.file),
        stop_after: opts.stop_after,
        cache: StageCache { dir: scene.output.join("stages") },
        rcache: StageCache { dir: result_dir.join("stages") },
    };
    // What an interrupted earlier run left half-written is removed first.
    let swept =
        matchfuse::util::atomic::sweep_stale(&scene.output, 3) + matchfuse::util::atomic::sweep_stale(&result_dir, 3);
    if swept > 0 {
        eprintln!("removed {swept} temporary file(s) an interrupted run left in {}", scene.output.display());
    }
    synth_stage(&mut runner, scene)?;
    let mut ds = matchfuse::datasets::scene::open_dataset(scene)?;
    colour_stage(&mut runner, scene, &mut ds)?;
    runner.report.source = serde_json::to_value(ds.summary()).expect("json");
    let cx = Ctx {
        scene,
        ds: &ds,
        p: &scene.pipeline,
        mode: scene.pipeline.matching.mode,
        frags: matchfuse::fragments::FragmentSet::new(scene.output.join("fragments")),
        feat_dir: scene.output.join("features"),
        result_dir: &result_dir,
    };
    let out = &scene.output;
    let finish = |u: &Unit, key: &str, count: Option<usize>| units::finish(out, u, key, count).map(Driven::Unit);
    let key_ingest = ingest_stage(&mut runner, &cx)?;
    match unit {
        Some(u @ Unit::Ingest) => {
            let n = matchfuse::fragments::fragment_count(&matchfuse::fragments::BuildConfig::of(cx.p), &ds);
            return finish(u, &key_ingest, Some(n));
        }
        Some(u @ Unit::Fragment(k)) => return finish(u, &fragment_unit(&cx, &key_ingest, *k)?, None),
        _ => {}
    }
    let (key_frag, fragments) = fragments_stage(&mut runner, &cx, &key_ingest)?;
    let n_frag = fragments.fragments.len();
    match unit {
        Some(u @ Unit::Fragments) => return finish(u, &key_frag, Some(n_frag)),
        Some(u @ Unit::Features(k)) => return finish(u, &features_unit(&cx, &key_frag, *k, n_frag)?, None),
        _ => {}
    }
    let links_ok: Vec<bool> = fragments.fragments.iter().map(|f| f.link_ok.unwrap_or(true)).collect();
    let (key_geo, key_col) = features_stage(&mut runner, &cx, &key_frag, n_frag)?;
    match unit {
        Some(u @ Unit::FeaturesAll) => return finish(u, &key_geo, Some(n_frag)),
        Some(u @ Unit::Pairs) => {
            let (key, n) = pairs_unit(&cx, &key_geo, &key_col, n_frag)?;
            return finish(u, &key, Some(n));
        }
        Some(u @ Unit::Matching(r)) => {
            return finish(u, &matching_unit(&cx, &key_geo, &key_col, n_frag, r.clone())?, None)
        }
        _ => {}
    }
    let (key_match, records) = matching_stage(&mut runner, &cx, &key_geo, &key_col, n_frag)?;
    if let Some(u @ Unit::MatchingAll) = unit {
        return finish(u, &key_match, Some(records.len()));
    }
    let (key_ba, poses, ba) = ba_stage(&mut runner, &cx, &key_match, &links_ok, &records)?;
    if let Some(u @ Unit::Ba) = unit {
        return finish(u, &key_ba, None);
    }

    let adjusted = matchfuse::fragments::frame_poses(&cx.frags, &poses)?;
    let (key_refine, frame_poses, bent) = refine_stage(&mut runner, &cx, &key_ba, &adjusted)?;
    if let Some(u @ Unit::Refine) = unit {
        return finish(u, &key_refine, None);
    }
    match unit {
        Some(u @ Unit::Chunks) => {
            let (key, n) = chunks_unit(&cx, &key_refine, &frame_poses)?;
            return finish(u, &key, Some(n));
        }
        Some(u @ Unit::FuseChunk(c)) => return finish(u, &chunk_unit(&cx, &key_refine, &frame_poses, *c)?, None),
        _ => {}
    }
    fuse_stage(&mut runner, &cx, &key_refine, &frame_poses)?;
    if let Some(u @ Unit::Fuse) = unit {
        return finish(u, &key_refine, None);
    }

    let (mut metrics, evaluation) = evaluate_stage(&mut runner, &cx, &key_ingest, &records, &ba, &frame_poses)?;
    metrics.seconds = t_all.elapsed().as_secs_f64();
    runner.report.section("total_seconds", metrics.seconds);
    std::fs::create_dir_all(&result_dir).map_err(|e| Error::io(&result_dir, e))?;
    let report_path = result_dir.join("report.json");
    runner.report.write(&report_path)?;
    // Exports read the finished outputs (and the report's colour registration).
    for &f in &scene.pipeline.export.formats {
        let dir = result_dir.join("export");
        crate::export::export(&ds, &cx.frags, &result_dir, f, &dir.join(f.name()), &dir.join("images"), &cx.feat_dir)?;
        eprintln!("export: {} -> {}", f.name(), dir.join(f.name()).display());
    }
    // Bent by the refine stage's measure or by the depth check's.
    let mut bent = bent;
    bent.extend(&ba.depth_check_fragments.bent);
    bent.sort_unstable();
    bent.dedup();
    let doubts = Doubts { unconnected: &ba.optimise.unconnected, bent: &bent, contradicted: &ba.depth_contradicted };
    let line = summary_line(scene, n_frag, frame_poses.frames.len(), &metrics, &report_path, &doubts);
    let mesh = matchfuse::io::mesh::read_mesh_file(&result_dir.join("mesh.ply"))?;
    let parts = crate::page::parts(&crate::page::PageInput {
        title: &format!("{} [{}]", scene.name, scene.pipeline.matching.mode.name()),
        summary: &line,
        mesh: &mesh,
        poses: &frame_poses.poses,
        truth: evaluation.truth.as_deref(),
        fragment_poses: &poses,
        records: &records,
        ba: &ba,
        wrong: &evaluation.wrong,
        stages: &runner.report.stages,
        metrics: &metrics,
        up: matchfuse::fusion::up_from_poses(&frame_poses.poses),
    })?;
    matchfuse::util::atomic::write_bytes(&result_dir.join("report.html"), crate::page::page(&parts).as_bytes())?;
    Ok(Driven::Finished(Box::new(RunSummary { report: runner.report, line, metrics, page: parts })))
}

/// What the run found doubtful in its own result, for the summary line.
struct Doubts<'a> {
    /// Fragments linked to fragment 0 by nothing.
    unconnected: &'a [usize],
    /// Fragments judged bent (by the depth check or the refine stage).
    bent: &'a [usize],
    /// Verified pairs the depth check left out.
    contradicted: &'a [[usize; 2]],
}

/// The run's one-line summary.
fn summary_line(
    scene: &Scene,
    n_frag: usize,
    frames: usize,
    metrics: &Metrics,
    report_path: &Path,
    doubts: &Doubts,
) -> String {
    let unconnected = doubts.unconnected;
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
    if let Some(a) = metrics.depth_agreement {
        line.push_str(&format!("; depth agreement across fragments {:.1}%", 100.0 * a));
        if let Some(g) = metrics.depth_agreement_given {
            line.push_str(&format!(" (the dataset's poses {:.1}%)", 100.0 * g));
        }
    }
    if !unconnected.is_empty() {
        line.push_str(&format!(
            "; fragments {unconnected:?} are linked to fragment 0 by no verified pair or odometry (placed by chaining: the trajectory error across them is not meaningful)"
        ));
    }
    if !doubts.contradicted.is_empty() {
        let list: Vec<String> = doubts.contradicted.iter().map(|[a, b]| format!("({a}, {b})")).collect();
        line.push_str(&format!("; pairs contradicted by the depth, left out: {}", list.join(" ")));
    }
    if !doubts.bent.is_empty() {
        line.push_str(&format!(
            "; fragments {:?} bent by their own tracking (report.json ba.depth_check_fragments, refine.fragments)",
            doubts.bent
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
