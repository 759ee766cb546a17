//! The first stages: synthesis of a synthetic scene's frames
//! ([`matchfuse::synth::ensure`]), the colour registration
//! ([`matchfuse::datasets::colour_align`]) and ingest (every frame decoded
//! once, depth statistics: [`matchfuse::datasets::stats::scan`]).

use super::runner::{config_key, Cache, Ctx, Runner};
use crate::report::StageClock;
use matchfuse::config::{Scene, Source};
use matchfuse::datasets::colour_align::{estimate_colour_registration, ColourRegistration};
use matchfuse::datasets::stats::IngestSummary;
use matchfuse::datasets::Dataset;
use matchfuse::error::Result;
pub(crate) fn synth_stage(runner: &mut Runner, scene: &Scene) -> Result<()> {
    if let Source::Synthetic { spec, dir } = &scene.source {
        let t = StageClock::start();
        // The synthesis summary is kept with the stage cache, so every run
        // of the scene (and every workflow unit) reports the same section.
        let key = config_key("synth", &[&dir.display().to_string()], spec);
        match matchfuse::synth::ensure(spec, dir)? {
            Some(s) => {
                eprintln!(
                    "synth: {} frames in {:.1} s ({:.1} frames/s) -> {}",
                    s.frames,
                    s.seconds,
                    s.frames_per_second,
                    dir.display()
                );
                let v = serde_json::to_value(&s).expect("json");
                runner.cache.mark("synth", &key, &v)?;
                runner.report.section("synth", &v);
            }
            None => {
                if let Some(v) = runner.cache.fresh("synth", &key, &[]) {
                    runner.report.section("synth", &v);
                }
            }
        }
        runner.report.stage("synth", &t);
    }
    Ok(())
}
/// The colour-registration step of ingest: estimated once (cached with the
/// dataset's identity), recorded in the report, and installed in `ds` so
/// every later `read_frame` returns colour on the depth pixels.
pub(crate) fn colour_stage(runner: &mut Runner, scene: &Scene, ds: &mut Dataset) -> Result<()> {
    let mode = scene.pipeline.ingest.colour_registration;
    let key = config_key("colour", &[&data_id(ds)], &mode);
    let reg: Option<ColourRegistration> =
        runner.stage(Cache::Scene.stage("colour", &key, &[]), || estimate_colour_registration(ds, mode))?;
    if let Some(r) = &reg {
        if r.applied {
            eprintln!("colour: {}", r.verdict);
            ds.colour_mapping = Some(r.mapping);
        }
        runner.report.section("colour_registration", r);
    }
    Ok(())
}
/// What identifies the frames a run reads (and how their colour is read).
fn data_id(ds: &Dataset) -> String {
    format!("{}|{}|{}|{:?}", ds.root.display(), ds.len(), ds.layout.name(), ds.intrinsics.as_array())
}
/// Returns the stage key.
pub(crate) fn ingest_stage(runner: &mut Runner, cx: &Ctx) -> Result<String> {
    let ds = cx.ds;
    let key = config_key("ingest", &[&data_id(ds)], &(&ds.colour_mapping, &cx.p.ingest));
    let s: IngestSummary =
        runner.stage(Cache::Scene.stage("ingest", &key, &[]), || matchfuse::datasets::stats::scan(&cx.p.ingest, ds))?;
    runner.report.section("frames", s.frames);
    runner.report.section("depth", &s.depth);
    runner.report.section("ingest", &s);
    Ok(key)
}
