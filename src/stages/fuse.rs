//! The fuse stage over [`matchfuse::fusion::fuse_and_export`]: keyed by the
//! refined poses' key and the config fusion reads ([`FusionConfig`]); writes
//! `mesh.ply`, `mesh.obj`, `preview.png`, `trajectory.log` and
//! `trajectory.tum` into the result folder. A chunk plan and chunks that
//! workflow units wrote (`matchfuse stage chunks`, `matchfuse stage fuse
//! --chunk C`) are taken from `<result>/units/fuse/<key>/`.

use super::runner::{config_key, Cache, Ctx, Runner};
use crate::pipeline::units;
use matchfuse::error::{Error, Result};
use matchfuse::fragments::FramePoses;
use matchfuse::fusion::{fuse_and_export, fuse_global_chunk, plan_global, FuseSection, FusionConfig};
use matchfuse::tsdf::chunks::{read_plan, write_chunk, write_plan};

fn fuse_key(cx: &Ctx, key_refine: &str) -> (FusionConfig, String) {
    let cfg = FusionConfig::of(cx.p);
    let key = config_key("fuse", &[key_refine], &cfg);
    (cfg, key)
}

pub(crate) fn fuse_stage(runner: &mut Runner, cx: &Ctx, key_refine: &str, fp: &FramePoses) -> Result<()> {
    let (cfg, key) = fuse_key(cx, key_refine);
    let mesh_path = cx.result_dir.join("mesh.ply");
    let dir = units::stage_dir(cx.result_dir, "fuse", &key);
    let section: FuseSection = runner
        .stage(Cache::Result.stage("fuse", &key, std::slice::from_ref(&mesh_path)), || {
            fuse_and_export(&cfg, cx.ds, &fp.frames, &fp.poses, cx.result_dir, Some(&dir))
        })?;
    units::clear(cx.result_dir, "fuse");
    runner.report.section("fuse", &section);
    Ok(())
}

/// Workflow unit: the chunk plan, into the stage's units folder. Returns
/// the stage key and the number of chunks.
pub(crate) fn chunks_unit(cx: &Ctx, key_refine: &str, fp: &FramePoses) -> Result<(String, usize)> {
    let (cfg, key) = fuse_key(cx, key_refine);
    let dir = units::stage_dir(cx.result_dir, "fuse", &key);
    let plan = plan_global(&cfg, cx.ds, &fp.frames, &fp.poses)?;
    write_plan(&dir, &plan)?;
    Ok((key, plan.chunks()))
}

/// Workflow unit: chunk `c` of the plan fused and meshed.
pub(crate) fn chunk_unit(cx: &Ctx, key_refine: &str, fp: &FramePoses, c: usize) -> Result<String> {
    let (cfg, key) = fuse_key(cx, key_refine);
    let dir = units::stage_dir(cx.result_dir, "fuse", &key);
    let plan = read_plan(&dir)?
        .ok_or_else(|| Error::input(&dir, "no chunk plan here: run the unit `matchfuse stage chunks` first"))?;
    if c >= plan.chunks() {
        return Err(Error::Usage(format!("--chunk {c}: the plan has {} chunks (0..{})", plan.chunks(), plan.chunks())));
    }
    let (part, stats) = fuse_global_chunk(&cfg, cx.ds, &fp.frames, &fp.poses, &plan, c)?;
    write_chunk(&dir, c, &part, &stats)?;
    Ok(key)
}
