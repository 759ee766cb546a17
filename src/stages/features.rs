//! The features stage over [`matchfuse::features`]: per modality a cache entry
//! keyed by the fragments' key and the modality's config (geometry also by
//! the descriptor weights' bytes); outputs `features/geometry_K.bin` and
//! `features/colour_K.bin`, one file a fragment. A fragment's features that
//! a workflow unit computed (`matchfuse stage features --fragment K`) are
//! taken from `<output>/units/features-<modality>/<key>/`.

use super::runner::{bytes_key, config_key, stop_check, timed, Cache, Ctx, Runner};
use crate::pipeline::units;
use crate::report::StageClock;
use indicatif::ParallelProgressIterator;
use matchfuse::error::Result;
use matchfuse::features::{colour, colour_path, geometry, geometry_path, load_network, read, write, FragmentFeatures};
use matchfuse::features::{ColourFeaturesSummary, ColourInput, FeaturesSection, GeometryFeaturesSummary};
use rayon::prelude::*;
use std::path::PathBuf;

/// Returns the geometry and colour feature keys.
pub(crate) fn features_stage(runner: &mut Runner, cx: &Ctx, key_frag: &str, n_frag: usize) -> Result<(String, String)> {
    let (p, mode, scene) = (cx.p, cx.mode, cx.scene);
    let t = StageClock::start();
    // The descriptor weights' content is part of the key (a new shipped
    // model, or a weights file rewritten in place, recomputes features).
    let net = if mode.geometry() { Some(load_network(scene)?) } else { None };
    let net_id = net.as_ref().map(|n| bytes_key(&matchfuse::nn::weights::to_bytes(n))).unwrap_or_default();
    let (key_geo, key_col) = feature_keys(cx, key_frag, &net_id);
    let colour_cfg = ColourInput::of(p);
    let out = &cx.scene.output;
    let (geo_units, col_units) =
        (units::stage_dir(out, "features-geometry", &key_geo), units::stage_dir(out, "features-colour", &key_col));
    let mut section = FeaturesSection::default();
    let mut skipped = true;
    if let Some(net) = &net {
        let outs: Vec<PathBuf> = (0..n_frag).map(|k| geometry_path(&cx.feat_dir, k)).collect();
        let (v, s) = runner.cached(Cache::Scene.stage("features-geometry", &key_geo, &outs), || {
            let bases = cx.frags.read_bases()?;
            let pb = matchfuse::util::progress_bar(n_frag as u64, "geometry");
            let secs: Vec<f64> = (0..n_frag)
                .map(|k| {
                    if let Some(u) = units::take_feature_unit(&geo_units, k, &outs[k])? {
                        pb.inc(1);
                        return Ok(u.seconds);
                    }
                    let (f, s) = geometry(&p.features, &cx.frags, k, net, &orientation(p, &bases, k))?;
                    write(&outs[k], &f)?;
                    pb.inc(1);
                    Ok(s)
                })
                .collect::<Result<_>>()?;
            pb.finish_and_clear();
            Ok(GeometryFeaturesSummary {
                descriptor: p.features.descriptor,
                keypoints: p.features.keypoints,
                seconds_per_fragment: secs,
            })
        })?;
        skipped &= s;
        section.geometry = Some(v);
    }
    if mode.colour() {
        let outs: Vec<PathBuf> = (0..n_frag).map(|k| colour_path(&cx.feat_dir, k)).collect();
        let (v, s) = runner.cached(Cache::Scene.stage("features-colour", &key_col, &outs), || {
            let pb = matchfuse::util::progress_bar(n_frag as u64, "colour");
            let res: Vec<(usize, f64)> = (0..n_frag)
                .into_par_iter()
                .progress_with(pb.clone())
                .map(|k| {
                    if let Some(u) = units::take_feature_unit(&col_units, k, &outs[k])? {
                        return Ok((u.features, u.seconds));
                    }
                    let (f, s) = colour(&colour_cfg, cx.ds, &cx.frags, k)?;
                    write(&outs[k], &f)?;
                    Ok((f.len(), s))
                })
                .collect::<Result<_>>()?;
            pb.finish_and_clear();
            Ok(ColourFeaturesSummary {
                features_per_fragment: res.iter().map(|r| r.0).collect(),
                seconds_per_fragment: res.iter().map(|r| r.1).collect(),
            })
        })?;
        skipped &= s;
        section.colour = Some(v);
    }
    units::clear(out, "features-geometry");
    units::clear(out, "features-colour");
    timed(&mut runner.report, "features", skipped, &t, ());
    runner.report.section("features", &section);
    stop_check(runner.stop_after, "features")?;
    Ok((key_geo, key_col))
}

/// The descriptor's orientation for fragment `k` (common to all fragments, or its own).
fn orientation(
    p: &matchfuse::config::PipelineConfig,
    bases: &[matchfuse::geometry::Pose],
    k: usize,
) -> nalgebra::UnitQuaternion<f64> {
    if p.features.common_orientation {
        (bases[0].inverse() * bases[k]).rotation
    } else {
        nalgebra::UnitQuaternion::identity()
    }
}

/// The geometry and colour feature stages' keys.
fn feature_keys(cx: &Ctx, key_frag: &str, net_id: &str) -> (String, String) {
    (
        config_key("features-geometry", &[key_frag, net_id], &cx.p.features),
        config_key("features-colour", &[key_frag], &ColourInput::of(cx.p)),
    )
}

/// Workflow unit: fragment `k`'s features of the run's modalities, into the
/// stages' units folders. Returns the geometry key (or the colour key
/// without geometry).
pub(crate) fn features_unit(cx: &Ctx, key_frag: &str, k: usize, n_frag: usize) -> Result<String> {
    if k >= n_frag {
        return Err(matchfuse::Error::Usage(format!("--fragment {k}: the scene has {n_frag} fragments (0..{n_frag})")));
    }
    let (p, mode, out) = (cx.p, cx.mode, &cx.scene.output);
    let net = if mode.geometry() { Some(load_network(cx.scene)?) } else { None };
    let net_id = net.as_ref().map(|n| bytes_key(&matchfuse::nn::weights::to_bytes(n))).unwrap_or_default();
    let (key_geo, key_col) = feature_keys(cx, key_frag, &net_id);
    if let Some(net) = &net {
        let bases = cx.frags.read_bases()?;
        let (f, s) = geometry(&p.features, &cx.frags, k, net, &orientation(p, &bases, k))?;
        units::write_feature_unit(&units::stage_dir(out, "features-geometry", &key_geo), k, &f, s)?;
    }
    if mode.colour() {
        let (f, s) = colour(&ColourInput::of(p), cx.ds, &cx.frags, k)?;
        units::write_feature_unit(&units::stage_dir(out, "features-colour", &key_col), k, &f, s)?;
    }
    Ok(if mode.geometry() { key_geo } else { key_col })
}

/// A fragment's features of the run's modalities.
pub(crate) fn load_features(cx: &Ctx, k: usize) -> Result<(Option<FragmentFeatures>, Option<FragmentFeatures>)> {
    let g = if cx.mode.geometry() { Some(read(&geometry_path(&cx.feat_dir, k))?) } else { None };
    let c = if cx.mode.colour() { Some(read(&colour_path(&cx.feat_dir, k))?) } else { None };
    Ok((g, c))
}
