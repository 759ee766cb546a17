//! The fragments stage over [`matchfuse::fragments::build`]: keyed by the
//! ingest key, the config the build reads ([`BuildConfig`]) and the frame
//! selection; its output is the fragment set in `<output>/fragments`.
//! Fragments a workflow unit built (`matchfuse stage fragment`) are taken
//! from `<output>/units/fragments/<key>/`.

use super::runner::{config_key, Cache, Ctx, Runner};
use crate::pipeline::units;
use matchfuse::error::Result;
use matchfuse::fragments::{build, summary_lines, BuildConfig, FragmentsReport};

/// Returns the stage key and the fragments section (as a resumed run reads it back).
pub(crate) fn fragments_stage(runner: &mut Runner, cx: &Ctx, key_ingest: &str) -> Result<(String, FragmentsReport)> {
    let cfg = BuildConfig::of(cx.p);
    let key = fragments_key(cx, key_ingest);
    let units = units::stage_dir(&cx.scene.output, "fragments", &key);
    let section: FragmentsReport =
        runner.stage(Cache::Scene.stage("fragments", &key, &[cx.frags.bases_path()]), || {
            let fr = build(&cfg, cx.ds, &cx.frags.dir, &cx.scene.file, Some(&units))?;
            for l in summary_lines(&fr) {
                eprintln!("{l}");
            }
            Ok(fr)
        })?;
    units::clear(&cx.scene.output, "fragments");
    runner.report.section("fragments", &section);
    Ok((key, section))
}

/// The fragments stage's key (what its units are filed under).
pub(crate) fn fragments_key(cx: &Ctx, key_ingest: &str) -> String {
    config_key("fragments", &[key_ingest], &(&BuildConfig::of(cx.p), &cx.scene.frames))
}

/// Workflow unit: fragment `k` built alone into the stage's units folder.
pub(crate) fn fragment_unit(cx: &Ctx, key_ingest: &str, k: usize) -> Result<String> {
    let key = fragments_key(cx, key_ingest);
    let units = units::stage_dir(&cx.scene.output, "fragments", &key);
    let s = matchfuse::fragments::build_unit(&BuildConfig::of(cx.p), cx.ds, k, &units, &cx.scene.file)?;
    eprintln!("fragment {k}: {} frames, {} tracked, {} points, {:.1} s", s.frames, s.tracked, s.points, s.seconds);
    Ok(key)
}
