//! The fuse stage over [`matchfuse::fusion::fuse_and_export`]: keyed by the
//! refined poses' key and the config fusion reads ([`FusionConfig`]); writes
//! `mesh.ply`, `mesh.obj`, `preview.png`, `trajectory.log` and
//! `trajectory.tum` into the result folder.

use super::runner::{config_key, Cache, Ctx, Runner};
use matchfuse::error::Result;
use matchfuse::fragments::FramePoses;
use matchfuse::fusion::{fuse_and_export, FuseSection, FusionConfig};

pub(crate) fn fuse_stage(runner: &mut Runner, cx: &Ctx, key_refine: &str, fp: &FramePoses) -> Result<()> {
    let cfg = FusionConfig::of(cx.p);
    let key = config_key("fuse", &[key_refine], &cfg);
    let mesh_path = cx.result_dir.join("mesh.ply");
    let section: FuseSection = runner
        .stage(Cache::Result.stage("fuse", &key, std::slice::from_ref(&mesh_path)), || {
            fuse_and_export(&cfg, cx.ds, &fp.frames, &fp.poses, cx.result_dir)
        })?;
    runner.report.section("fuse", &section);
    Ok(())
}
