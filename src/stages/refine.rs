//! The refine stage: each round fuses every frame at its current pose into
//! the global TSDF and re-aligns every frame to it
//! ([`crate::tracking::refine`]). Writes `frames_refined.log` (the frames'
//! `world_from_camera`, headers `frame frame frames`) into the result folder;
//! with `refine.rounds: 0` the frames keep their bundle-adjusted poses.

use super::fuse::{fuse_selected, write_frame_log, FramePoses};
use super::runner::{bytes_key, json, stage_key, Cache, Ctx, Runner};
use crate::error::{Error, Result};
use crate::io::text::read_text;
use crate::io::trajectory::{log_to_trajectory, parse_log};
use crate::tracking::refine::{realign, RoundSummary};
use serde::{Deserialize, Serialize};

/// The stage's report section.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RefineSection {
    pub rounds: Vec<RoundSummary>,
}

/// Returns a key of the refined poses (the stage's key and the bytes of
/// `frames_refined.log`) and the frames at those poses.
pub(crate) fn refine_stage(
    runner: &mut Runner,
    cx: &Ctx,
    key_ba: &str,
    fp: &FramePoses,
) -> Result<(String, FramePoses)> {
    let key = stage_key(&[
        "refine",
        key_ba,
        &json(&cx.p.refine),
        &json(&cx.p.tracking),
        &json(&cx.p.global),
        &json(&cx.p.tsdf),
        &json(&cx.p.ingest),
    ]);
    let path = cx.result_dir.join("frames_refined.log");
    let section: RefineSection = runner.stage(Cache::Result.stage("refine", &key, std::slice::from_ref(&path)), || {
        let rc = &cx.p.refine;
        // The frames of the global model (`global.frame_step`) at the refinement's resolution.
        let res = (rc.voxel_size_m, rc.truncation_m, cx.p.global.frame_step);
        let mut poses = fp.poses.clone();
        let mut rounds = Vec::new();
        for r in 0..rc.rounds {
            let (model, _, _) =
                fuse_selected(cx.scene, cx.ds, &fp.frames, &poses, res, &format!("refine {}: fuse", r + 1))?;
            let pb = crate::util::progress_bar(fp.frames.len() as u64, &format!("refine {}: align", r + 1));
            let (next, summary) =
                realign(cx.ds, model, &fp.frames, &poses, &cx.p.tracking, rc, Some(&pb))?;
            pb.finish_and_clear();
            eprintln!(
                "refine round {}: {} of {} frames re-aligned, moved median {:.2} cm (95 % {:.2}, max {:.2}); {} kept their pose; {:.1} s",
                r + 1,
                summary.refined,
                summary.frames,
                100.0 * summary.moved_median_m,
                100.0 * summary.moved_p95_m,
                100.0 * summary.moved_max_m,
                summary.kept.len(),
                summary.seconds
            );
            poses = next;
            rounds.push(summary);
        }
        write_frame_log(&path, &fp.frames, &poses, cx.ds.len())?;
        Ok(RefineSection { rounds })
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
    let key_out = stage_key(&[&key, &bytes_key(text.as_bytes())]);
    Ok((key_out, FramePoses { poses, ..fp.clone() }))
}
