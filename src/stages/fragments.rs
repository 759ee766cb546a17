//! The fragments stage over [`matchfuse::fragments::build`]: keyed by the
//! ingest key, the config the build reads ([`BuildConfig`]) and the frame
//! selection; its output is the fragment set in `<output>/fragments`.

use super::runner::{config_key, Cache, Ctx, Runner};
use matchfuse::error::Result;
use matchfuse::fragments::{build, summary_lines, BuildConfig, FragmentsReport};

/// Returns the stage key and the fragments section (as a resumed run reads it back).
pub(crate) fn fragments_stage(runner: &mut Runner, cx: &Ctx, key_ingest: &str) -> Result<(String, FragmentsReport)> {
    let cfg = BuildConfig::of(cx.p);
    let key = config_key("fragments", &[key_ingest], &(&cfg, &cx.scene.frames));
    let section: FragmentsReport =
        runner.stage(Cache::Scene.stage("fragments", &key, &[cx.frags.bases_path()]), || {
            let fr = build(&cfg, cx.ds, &cx.frags.dir, &cx.scene.file)?;
            for l in summary_lines(&fr) {
                eprintln!("{l}");
            }
            Ok(fr)
        })?;
    runner.report.section("fragments", &section);
    Ok((key, section))
}
