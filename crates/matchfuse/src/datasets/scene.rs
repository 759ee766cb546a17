//! The dataset a scene file points at: its folder and layout, or the
//! synthetic sequence (synthesised first when it is not on disk), with the
//! scene's frame selection applied.

use crate::config::Scene;
use crate::datasets::Dataset;
use crate::error::Result;

/// Open a scene's dataset, synthesising a synthetic scene's sequence first
/// when it is not on disk.
pub fn open_scene_dataset(scene: &Scene) -> Result<Dataset> {
    if let crate::config::Source::Synthetic { spec, dir } = &scene.source {
        crate::synth::ensure(spec, dir)?;
    }
    open_dataset(scene)
}
/// Open the dataset a scene points at (after synthesis, for synthetic scenes).
pub fn open_dataset(scene: &Scene) -> Result<Dataset> {
    let (path, layout) = match &scene.source {
        crate::config::Source::Dataset { path, layout } => (path.clone(), *layout),
        crate::config::Source::Synthetic { dir, .. } => (dir.clone(), Some(crate::datasets::Layout::ThreeDMatch)),
    };
    let mut ds = Dataset::open(&path, layout, scene.intrinsics_override())?;
    let total = ds.len();
    ds.select(scene.frames.start, scene.frames.end, scene.frames.stride);
    if ds.is_empty() {
        return Err(crate::Error::input(
            &scene.file,
            format!(
                "frames: start {} / end {:?} / stride {} select no frames of {} ({} frames)",
                scene.frames.start,
                scene.frames.end,
                scene.frames.stride,
                path.display(),
                total
            ),
        ));
    }
    Ok(ds)
}
