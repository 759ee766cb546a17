//! The features stage over [`matchfuse::features`]: per modality a cache entry
//! keyed by the fragments' key and the modality's config (geometry also by
//! the descriptor weights' bytes); outputs `features/geometry_K.bin` and
//! `features/colour_K.bin`, one file a fragment.

use super::runner::{bytes_key, config_key, stop_check, timed, Cache, Ctx, Runner};
use indicatif::ParallelProgressIterator;
use matchfuse::error::Result;
use matchfuse::features::{colour, colour_path, geometry, geometry_path, load_network, read, write, FragmentFeatures};
use matchfuse::features::{ColourFeaturesSummary, ColourInput, FeaturesSection, GeometryFeaturesSummary};
use rayon::prelude::*;
use std::path::PathBuf;
use std::time::Instant;

/// Returns the geometry and colour feature keys.
pub(crate) fn features_stage(runner: &mut Runner, cx: &Ctx, key_frag: &str, n_frag: usize) -> Result<(String, String)> {
    let (p, mode, scene) = (cx.p, cx.mode, cx.scene);
    let t = Instant::now();
    // The descriptor weights' content is part of the key (a new shipped
    // model, or a weights file rewritten in place, recomputes features).
    let net = if mode.geometry() { Some(load_network(scene)?) } else { None };
    let net_id = net.as_ref().map(|n| bytes_key(&matchfuse::nn::weights::to_bytes(n))).unwrap_or_default();
    let key_geo = config_key("features-geometry", &[key_frag, &net_id], &p.features);
    let colour_cfg = ColourInput::of(p);
    let key_col = config_key("features-colour", &[key_frag], &colour_cfg);
    let mut section = FeaturesSection::default();
    let mut skipped = true;
    if let Some(net) = &net {
        let outs: Vec<PathBuf> = (0..n_frag).map(|k| geometry_path(&cx.feat_dir, k)).collect();
        let (v, s) = runner.cached(Cache::Scene.stage("features-geometry", &key_geo, &outs), || {
            let bases = cx.frags.read_bases()?;
            let pb = matchfuse::util::progress_bar(n_frag as u64, "geometry");
            let secs: Vec<f64> = (0..n_frag)
                .map(|k| {
                    let orientation = if p.features.common_orientation {
                        (bases[0].inverse() * bases[k]).rotation
                    } else {
                        nalgebra::UnitQuaternion::identity()
                    };
                    let (f, s) = geometry(&p.features, &cx.frags, k, net, &orientation)?;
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
    timed(&mut runner.report, "features", skipped, t, ());
    runner.report.section("features", &section);
    stop_check(runner.stop_after, "features")?;
    Ok((key_geo, key_col))
}

/// A fragment's features of the run's modalities.
pub(crate) fn load_features(cx: &Ctx, k: usize) -> Result<(Option<FragmentFeatures>, Option<FragmentFeatures>)> {
    let g = if cx.mode.geometry() { Some(read(&geometry_path(&cx.feat_dir, k))?) } else { None };
    let c = if cx.mode.colour() { Some(read(&colour_path(&cx.feat_dir, k))?) } else { None };
    Ok((g, c))
}
