//! The refine stage over [`matchfuse::tracking::refine::refine`]: keyed by the
//! BA key and the config refinement reads ([`RefineInput`]); writes
//! `frames_refined.log` (the frames' `world_from_camera`, headers `frame
//! frame frames`) into the result folder. With `refine.rounds: 0` the
//! frames keep their bundle-adjusted poses.

use super::runner::{bytes_key, config_key, Cache, Ctx, Runner};
use matchfuse::error::{Error, Result};
use matchfuse::fragments::FramePoses;
use matchfuse::io::text::read_text;
use matchfuse::io::trajectory::{log_to_trajectory, parse_log, write_frame_log};
use matchfuse::tracking::refine::{refine, RefineInput, RefineSection};

/// Returns a key of the refined poses (the stage's key and the bytes of
/// `frames_refined.log`), the frames at those poses and the fragments
/// judged bent.
pub(crate) fn refine_stage(
    runner: &mut Runner,
    cx: &Ctx,
    key_ba: &str,
    fp: &FramePoses,
) -> Result<(String, FramePoses, Vec<usize>)> {
    let cfg = RefineInput::of(cx.p);
    let key = config_key("refine", &[key_ba], &cfg);
    let path = cx.result_dir.join("frames_refined.log");
    let section: RefineSection =
        runner.stage(Cache::Result.stage("refine", &key, std::slice::from_ref(&path)), || {
            let (poses, section) = refine(&cfg, cx.ds, fp)?;
            write_frame_log(&path, &fp.frames, &poses, cx.ds.len())?;
            Ok(section)
        })?;
    runner.report.section("refine", &section);
    // The poses handed on are the ones on disk, for a fresh run and a resumed one alike.
    // Read once: the poses, and the key later stages take from their text.
    let text = read_text(&path)?;
    let log = parse_log(&text, &path)?;
    let poses = log_to_trajectory(&log, &path)?;
    if log.len() != fp.frames.len() || log.iter().zip(&fp.frames).any(|(e, &f)| e.i != f) {
        return Err(Error::input(&path, format!("expected the poses of the run's {} frames", fp.frames.len())));
    }
    let key_out = config_key("refined-poses", &[&key, &bytes_key(text.as_bytes())], &());
    Ok((key_out, FramePoses { poses, ..fp.clone() }, section.bent))
}
