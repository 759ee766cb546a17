//! The matching stage over [`matchfuse::registration::fragment_pairs`]: keyed
//! by the feature keys of the run's modalities and the matching config;
//! writes `pairs.json` (every candidate with both modalities' outcomes).

use super::features::load_features;
use super::runner::{config_key, Cache, Ctx, Runner};
use matchfuse::error::Result;
use matchfuse::registration::fragment_pairs::{read_pairs, register_all, FragmentInput, MatchingSummary, PairRecord};
use matchfuse::util::atomic::write_bytes;
use rayon::prelude::*;

/// Returns the stage key and the pair records (as `pairs.json` holds them).
pub(crate) fn matching_stage(
    runner: &mut Runner,
    cx: &Ctx,
    key_geo: &str,
    key_col: &str,
    n_frag: usize,
) -> Result<(String, Vec<PairRecord>)> {
    let (p, mode) = (cx.p, cx.mode);
    let pairs_path = cx.result_dir.join("pairs.json");
    let upstream = [if mode.geometry() { key_geo } else { "" }, if mode.colour() { key_col } else { "" }];
    let key = config_key("matching", &upstream, &(&p.matching, p.colour.ratio));
    let section: MatchingSummary =
        runner.stage(Cache::Result.stage("matching", &key, std::slice::from_ref(&pairs_path)), || {
            let inputs: Vec<FragmentInput> = (0..n_frag)
                .into_par_iter()
                .map(|k| {
                    let (g, c) = load_features(cx, k)?;
                    FragmentInput::load(&cx.frags, k, g, c)
                })
                .collect::<Result<_>>()?;
            let (recs, summary) = register_all(&inputs, mode, &p.matching, p.colour.ratio as f32);
            write_bytes(&pairs_path, serde_json::to_string(&recs).expect("json").as_bytes())?;
            Ok(summary)
        })?;
    runner.report.section("matching", &section);
    // Read back, as a resumed run does.
    Ok((key, read_pairs(&pairs_path)?))
}
