//! The matching stage over [`matchfuse::registration::fragment_pairs`]: keyed
//! by the feature keys of the run's modalities and the matching config;
//! writes `pairs.json` (every candidate with both modalities' outcomes). A
//! candidate list and pair batches that workflow units wrote (`matchfuse
//! stage pairs`, `matchfuse stage matching --pairs A..B`) are taken from
//! `<result>/units/matching/<key>/`.

use super::features::load_features;
use super::runner::{config_key, Cache, Ctx, Runner};
use crate::pipeline::units;
use matchfuse::error::Result;
use matchfuse::registration::fragment_pairs::{candidates, read_pairs, register_candidates, summarise};
use matchfuse::registration::fragment_pairs::{FragmentInput, MatchingSummary, PairRecord};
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
    let key = matching_key(cx, key_geo, key_col);
    let dir = units::stage_dir(cx.result_dir, "matching", &key);
    let section: MatchingSummary =
        runner.stage(Cache::Result.stage("matching", &key, std::slice::from_ref(&pairs_path)), || {
            let inputs = load_inputs(cx, n_frag)?;
            let cands = match units::read_candidates(&dir)? {
                Some(c) => c,
                None => retrieve(cx, &inputs),
            };
            let known = units::read_batches(&dir)?;
            let ratio = p.colour.ratio as f32;
            let recs = register_candidates(&inputs, &cands.pairs, |i| known.get(&i).cloned(), mode, &p.matching, ratio);
            write_bytes(&pairs_path, serde_json::to_string(&recs).expect("json").as_bytes())?;
            Ok(summarise(mode, n_frag, &recs, cands.retrieval_seconds))
        })?;
    units::clear(cx.result_dir, "matching");
    runner.report.section("matching", &section);
    // Read back, as a resumed run does.
    Ok((key, read_pairs(&pairs_path)?))
}

fn matching_key(cx: &Ctx, key_geo: &str, key_col: &str) -> String {
    let mode = cx.mode;
    let upstream = [if mode.geometry() { key_geo } else { "" }, if mode.colour() { key_col } else { "" }];
    config_key("matching", &upstream, &(&cx.p.matching, cx.p.colour.ratio))
}

fn load_inputs(cx: &Ctx, n_frag: usize) -> Result<Vec<FragmentInput>> {
    (0..n_frag)
        .into_par_iter()
        .map(|k| {
            let (g, c) = load_features(cx, k)?;
            FragmentInput::load(&cx.frags, k, g, c)
        })
        .collect()
}

fn retrieve(cx: &Ctx, inputs: &[FragmentInput]) -> units::Candidates {
    let t = std::time::Instant::now();
    let pairs = candidates(inputs, &cx.p.matching, cx.p.colour.ratio as f32);
    units::Candidates { pairs, retrieval_seconds: t.elapsed().as_secs_f64() }
}

/// Workflow unit: the candidate list (retrieval), into the stage's units
/// folder. Returns the stage key and the number of candidates.
pub(crate) fn pairs_unit(cx: &Ctx, key_geo: &str, key_col: &str, n_frag: usize) -> Result<(String, usize)> {
    let key = matching_key(cx, key_geo, key_col);
    let dir = units::stage_dir(cx.result_dir, "matching", &key);
    let c = retrieve(cx, &load_inputs(cx, n_frag)?);
    write_bytes(&units::candidates_path(&dir), serde_json::to_string(&c).expect("json").as_bytes())?;
    Ok((key, c.pairs.len()))
}

/// Workflow unit: candidates `range` of the list registered, as one batch.
pub(crate) fn matching_unit(
    cx: &Ctx,
    key_geo: &str,
    key_col: &str,
    n_frag: usize,
    range: std::ops::Range<usize>,
) -> Result<String> {
    let key = matching_key(cx, key_geo, key_col);
    let dir = units::stage_dir(cx.result_dir, "matching", &key);
    let cands = units::read_candidates(&dir)?.ok_or_else(|| {
        matchfuse::Error::input(&dir, "no candidate list here: run the unit `matchfuse stage pairs` first")
    })?;
    let n = cands.pairs.len();
    if range.end > n {
        return Err(matchfuse::Error::Usage(format!(
            "--pairs {}..{}: the candidate list has {n} pairs (0..{n})",
            range.start, range.end
        )));
    }
    let inputs = load_inputs(cx, n_frag)?;
    let (p, mode) = (cx.p, cx.mode);
    let recs =
        register_candidates(&inputs, &cands.pairs[range.clone()], |_| None, mode, &p.matching, p.colour.ratio as f32);
    units::write_batch(&dir, &range, &recs)?;
    Ok(key)
}
