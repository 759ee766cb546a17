//! `matchfuse run`: the staged pipeline. For now: load the scene, synthesise
//! it when it is synthetic and not on disk, ingest every frame, build the
//! fragments, and write `report.json`. Later issues add fragments, descriptors, matching, bundle
//! adjustment and fusion as further stages.

use crate::config::{Scene, Source};
use crate::error::Result;
use crate::report::Report;
use std::time::Instant;

/// What a run produced, for the one-line summary.
pub struct RunSummary {
    pub report: Report,
    pub line: String,
}

pub fn run(scene: &Scene) -> Result<RunSummary> {
    let t0 = Instant::now();
    let mut report = Report::new(&scene.name, &scene.file);
    if let Source::Synthetic { spec, dir } = &scene.source {
        let t = Instant::now();
        if !crate::synth::is_synthesized(spec, dir) {
            let s = crate::synth::synthesize(spec, dir)?;
            eprintln!(
                "synth: {} frames in {:.1} s ({:.1} frames/s) -> {}",
                s.frames,
                s.seconds,
                s.frames_per_second,
                dir.display()
            );
            report.section("synth", &s);
        }
        report.stage("synth", t.elapsed().as_secs_f64());
    }
    let ds = crate::stages::ingest::open_dataset(scene)?;
    report.source = serde_json::json!({
        "path": ds.root.display().to_string(),
        "layout": ds.layout.name(),
        "frames": ds.len(),
        "intrinsics": ds.intrinsics.as_array(),
        "intrinsics_source": ds.intrinsics_source,
        "width": ds.intrinsics.width,
        "height": ds.intrinsics.height,
        "has_poses": ds.has_poses(),
        "depth_encoding": ds.depth_encoding.name(),
    });
    let ing = crate::stages::ingest::run(scene, &ds)?;
    report.stage("ingest", ing.seconds);
    report.section("frames", ing.frames);
    report.section("depth", &ing.depth);
    report.section("ingest", &ing);
    let fr = crate::stages::fragments::run(scene, &ds)?;
    for l in crate::stages::fragments::summary_lines(&fr) {
        eprintln!("{l}");
    }
    report.stage("fragments", fr.seconds);
    report.section("fragments", &fr);
    std::fs::create_dir_all(&scene.output).map_err(|e| crate::Error::io(&scene.output, e))?;
    let path = scene.output.join("report.json");
    report.section("total_seconds", t0.elapsed().as_secs_f64());
    report.write(&path)?;
    let line = format!(
        "{}: {} frames ({}) ingested at {:.0} frames/s, depth valid {:.0}%, median {:.2} m; {} fragments ({} frames failed tracking) in {:.1} s; report {}",
        scene.name,
        ing.frames,
        ds.layout.name(),
        ing.frames_per_second,
        100.0 * ing.depth.valid_fraction,
        ing.depth.median_m,
        fr.fragments.len(),
        fr.failed_frames,
        fr.seconds,
        path.display()
    );
    Ok(RunSummary { report, line })
}
