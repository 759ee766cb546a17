//! Units of work for a workflow engine (`matchfuse stage`, the Snakefile in
//! `workflow/`): one fragment built, one fragment's features, the candidate
//! list, one batch of candidate pairs registered, the global TSDF's chunk
//! plan, one chunk fused, and the stages whole (which gather what the units
//! left and compute only what is missing).
//!
//! A unit writes into `<output>/units/<stage>/<stage key>/`, so a unit of a
//! stale configuration is never taken; every file is written atomically and
//! last comes the unit's marker `<output>/units/done/<unit>.json`, so an
//! engine may retry or duplicate a unit. A stage gathers its units' files by
//! hard link (copy across file systems) into its own outputs, which are the
//! bytes `matchfuse run` writes, then removes its units' folder.

use matchfuse::error::{Error, Result};
use matchfuse::features::FragmentFeatures;
use matchfuse::registration::fragment_pairs::PairRecord;
pub use matchfuse::util::atomic::link_or_copy;
use matchfuse::util::atomic::write_bytes;
use serde::{Deserialize, Serialize};
use std::ops::Range;
use std::path::{Path, PathBuf};

/// One unit of one stage.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Unit {
    /// Synthesis (synthetic scenes), colour registration and ingest; its
    /// marker holds the fragment count.
    Ingest,
    /// Fragment K built alone.
    Fragment(usize),
    /// The fragments stage: gathers the fragment units, chains the base poses.
    Fragments,
    /// Fragment K's features (both modalities the run uses).
    Features(usize),
    /// The features stage: gathers the feature units.
    FeaturesAll,
    /// Candidate retrieval: the list of pairs to register; its marker holds their count.
    Pairs,
    /// Candidate pairs A..B (indices into the list) registered.
    Matching(Range<usize>),
    /// The matching stage: gathers the batches into `pairs.json`.
    MatchingAll,
    /// Line process and bundle adjustment (one unit a scene).
    Ba,
    /// Every frame re-aligned to the adjusted map (one unit a scene).
    Refine,
    /// The global TSDF's chunk plan; its marker holds the chunk count.
    Chunks,
    /// Chunk C of the global TSDF fused and meshed.
    FuseChunk(usize),
    /// The fuse stage: the mesh joined from the chunks (or of one volume).
    Fuse,
}

impl Unit {
    /// The marker's file stem: `fragment-3`, `matching-0-8`, `fragments`.
    pub fn name(&self) -> String {
        match self {
            Unit::Ingest => "ingest".into(),
            Unit::Fragment(k) => format!("fragment-{k}"),
            Unit::Fragments => "fragments".into(),
            Unit::Features(k) => format!("features-{k}"),
            Unit::FeaturesAll => "features".into(),
            Unit::Pairs => "pairs".into(),
            Unit::Matching(r) => format!("matching-{}-{}", r.start, r.end),
            Unit::MatchingAll => "matching".into(),
            Unit::Ba => "ba".into(),
            Unit::Refine => "refine".into(),
            Unit::Chunks => "chunks".into(),
            Unit::FuseChunk(c) => format!("fuse-{c}"),
            Unit::Fuse => "fuse".into(),
        }
    }
}

/// What a unit's marker records.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Marker {
    pub unit: String,
    /// The key of the stage the unit belongs to.
    pub key: String,
    /// The fragment count (ingest), the candidate count (pairs) or the chunk count (chunks).
    pub count: Option<usize>,
}

/// `<output>/units/<stage>/<key>`.
pub fn stage_dir(output: &Path, stage: &str, key: &str) -> PathBuf {
    output.join("units").join(stage).join(key)
}

/// The unit's marker path.
pub fn marker_path(output: &Path, unit: &Unit) -> PathBuf {
    output.join("units").join("done").join(format!("{}.json", unit.name()))
}

/// Write the unit's marker (last, atomically) and say what it did.
pub fn finish(output: &Path, unit: &Unit, key: &str, count: Option<usize>) -> Result<String> {
    let m = Marker { unit: unit.name(), key: key.to_string(), count };
    let p = marker_path(output, unit);
    write_bytes(&p, serde_json::to_string(&m).expect("json").as_bytes())?;
    Ok(format!("unit {}: done{} -> {}", m.unit, count.map(|c| format!(" ({c})")).unwrap_or_default(), p.display()))
}

/// Remove a stage's unit folders once the stage has gathered them.
pub fn clear(output: &Path, stage: &str) {
    let _ = std::fs::remove_dir_all(output.join("units").join(stage));
}

/// What a feature unit records beside its `K.bin`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FeatureUnit {
    pub features: usize,
    pub seconds: f64,
}

/// Write fragment `k`'s features of one modality as a unit into `dir`.
pub fn write_feature_unit(dir: &Path, k: usize, f: &FragmentFeatures, seconds: f64) -> Result<()> {
    matchfuse::features::write(&dir.join(format!("{k}.bin")), f)?;
    let u = FeatureUnit { features: f.len(), seconds };
    write_bytes(&dir.join(format!("{k}.json")), serde_json::to_string(&u).expect("json").as_bytes())
}

/// Fragment `k`'s feature unit in `dir`, linked to `out`, if a unit left one.
pub fn take_feature_unit(dir: &Path, k: usize, out: &Path) -> Result<Option<FeatureUnit>> {
    let p = dir.join(format!("{k}.json"));
    let Ok(text) = std::fs::read_to_string(&p) else {
        return Ok(None);
    };
    let u: FeatureUnit = serde_json::from_str(&text).map_err(|e| Error::input(&p, format!("a feature unit: {e}")))?;
    link_or_copy(&dir.join(format!("{k}.bin")), out)?;
    Ok(Some(u))
}

/// The candidate list a retrieval unit wrote.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Candidates {
    pub pairs: Vec<(usize, usize, usize)>,
    pub retrieval_seconds: f64,
}

pub fn candidates_path(dir: &Path) -> PathBuf {
    dir.join("candidates.json")
}

pub fn read_candidates(dir: &Path) -> Result<Option<Candidates>> {
    let p = candidates_path(dir);
    let Ok(text) = std::fs::read_to_string(&p) else {
        return Ok(None);
    };
    serde_json::from_str(&text).map(Some).map_err(|e| Error::input(&p, format!("a candidate list: {e}")))
}

fn batch_path(dir: &Path, r: &Range<usize>) -> PathBuf {
    dir.join(format!("pairs-{}-{}.json", r.start, r.end))
}

pub fn write_batch(dir: &Path, r: &Range<usize>, recs: &[PairRecord]) -> Result<()> {
    write_bytes(&batch_path(dir, r), serde_json::to_string(recs).expect("json").as_bytes())
}

/// Every batch the matching units left in `dir`, by candidate index.
pub fn read_batches(dir: &Path) -> Result<std::collections::HashMap<usize, PairRecord>> {
    let mut known = std::collections::HashMap::new();
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Ok(known);
    };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(range) = name.strip_prefix("pairs-").and_then(|n| n.strip_suffix(".json")) else {
            continue;
        };
        let Some(start) = range.split_once('-').and_then(|(a, _)| a.parse::<usize>().ok()) else {
            continue;
        };
        let p = e.path();
        let text = std::fs::read_to_string(&p).map_err(|e| Error::io(&p, e))?;
        let recs: Vec<PairRecord> =
            serde_json::from_str(&text).map_err(|e| Error::input(&p, format!("a matching batch: {e}")))?;
        for (i, r) in recs.into_iter().enumerate() {
            known.insert(start + i, r);
        }
    }
    Ok(known)
}

/// Parse `A..B` of a candidate list of `n` pairs.
pub fn parse_batch(s: &str) -> std::result::Result<Range<usize>, String> {
    let bad = || format!("--pairs {s}: expected A..B with A < B (candidate indices, B exclusive)");
    let (a, b) = s.split_once("..").ok_or_else(bad)?;
    let (a, b) = (a.trim().parse::<usize>().map_err(|_| bad())?, b.trim().parse::<usize>().map_err(|_| bad())?);
    if a >= b {
        return Err(bad());
    }
    Ok(a..b)
}
