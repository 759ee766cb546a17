//! The stage runner: the stage cache (a key and a section per stage on
//! disk), timing and `--stop-after`, done once for every stage; and `Ctx`,
//! what every stage of a run reads.

use crate::report::{Report, StageClock};
use matchfuse::config::pipeline::MatchingMode;
use matchfuse::config::Scene;
use matchfuse::datasets::Dataset;
use matchfuse::error::{Error, Result};
use matchfuse::util::atomic::write_bytes;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Bumped when a stage's output format or algorithm changes.
pub(crate) const VERSION: &str = "matchfuse-stages-11";

/// FNV-1a over the parts, as hex.
pub fn stage_key(parts: &[&str]) -> String {
    fnv1a(parts.iter().chain(std::iter::once(&VERSION)).flat_map(|p| p.bytes().chain(std::iter::once(0xff))))
}

/// FNV-1a of raw bytes, as hex.
pub(crate) fn bytes_key(bytes: &[u8]) -> String {
    fnv1a(bytes.iter().copied())
}

fn fnv1a(bytes: impl Iterator<Item = u8>) -> String {
    let h = bytes.fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ b as u64).wrapping_mul(0x100_0000_01b3));
    format!("{h:016x}")
}

/// A stage's key: its name, the keys of the stages it reads, and the typed
/// config it takes (serialised whole, so no field of it can be left out).
pub(crate) fn config_key<C: Serialize>(name: &str, upstream: &[&str], config: &C) -> String {
    let config = json(config);
    let parts: Vec<&str> =
        std::iter::once(name).chain(upstream.iter().copied()).chain(std::iter::once(config.as_str())).collect();
    stage_key(&parts)
}

/// A config section as the text its key hashes.
pub(crate) fn json<T: Serialize>(v: &T) -> String {
    serde_json::to_string(v).expect("config serialises")
}

/// Stage keys and their saved report sections under `<dir>/stages/`.
pub(crate) struct StageCache {
    pub(crate) dir: PathBuf,
}

impl StageCache {
    pub(crate) fn fresh(&self, name: &str, key: &str, outputs: &[PathBuf]) -> Option<serde_json::Value> {
        let k = std::fs::read_to_string(self.dir.join(format!("{name}.key"))).ok()?;
        if k.trim() != key || !outputs.iter().all(|p| p.exists()) {
            return None;
        }
        let s = std::fs::read_to_string(self.dir.join(format!("{name}.json"))).ok()?;
        serde_json::from_str(&s).ok()
    }

    pub(crate) fn mark(&self, name: &str, key: &str, section: &serde_json::Value) -> Result<()> {
        write_bytes(
            &self.dir.join(format!("{name}.json")),
            serde_json::to_string_pretty(section).expect("json").as_bytes(),
        )?;
        write_bytes(&self.dir.join(format!("{name}.key")), key.as_bytes())
    }
}

/// A stage after which a run may be stopped (`--stop-after`, for testing
/// resume): each names a stage section of the report.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum StopAfter {
    Ingest,
    Fragments,
    Features,
    Matching,
    Ba,
    Refine,
    Fuse,
}

pub(crate) fn stop_check(stop_after: Option<StopAfter>, stage: &str) -> Result<()> {
    // The command line's spelling of the variant is the stage's name.
    use clap::ValueEnum;
    if stop_after.and_then(|s| s.to_possible_value()).is_some_and(|v| v.get_name() == stage) {
        return Err(Error::Usage(format!("stopped after stage `{stage}` (--stop-after)")));
    }
    Ok(())
}

pub(crate) fn timed<T>(report: &mut Report, name: &str, skipped: bool, t: &StageClock, v: T) -> T {
    report.stage(name, t);
    if skipped {
        eprintln!("{name}: up to date, skipped");
    }
    v
}

/// What every stage of one run reads: the scene, its dataset and folders.
pub(crate) struct Ctx<'a> {
    pub(crate) scene: &'a Scene,
    pub(crate) ds: &'a Dataset,
    pub(crate) p: &'a matchfuse::config::PipelineConfig,
    pub(crate) mode: MatchingMode,
    pub(crate) frags: matchfuse::fragments::FragmentSet,
    pub(crate) feat_dir: PathBuf,
    pub(crate) result_dir: &'a Path,
}

/// Which stage cache: the scene's output (fragments and features, shared by
/// `compare`'s modes) or the result folder (matching onwards).
#[derive(Clone, Copy)]
pub(crate) enum Cache {
    Scene,
    Result,
}

/// Runs stages: skips a stage whose key and outputs are on disk, else
/// computes and records it; times every stage into the report and honours
/// `--stop-after`.
pub(crate) struct Runner {
    pub(crate) report: Report,
    /// `--stop-after`: the stage after which the run stops with an error.
    pub(crate) stop_after: Option<StopAfter>,
    pub(crate) cache: StageCache,
    pub(crate) rcache: StageCache,
}

/// One stage's identity: which cache, its name, key and the outputs that
/// must exist for it to count as done.
pub(crate) struct StageId<'k> {
    pub(crate) cache: Cache,
    pub(crate) name: &'k str,
    pub(crate) key: &'k str,
    pub(crate) outputs: &'k [PathBuf],
}

impl Cache {
    pub(crate) fn stage<'k>(self, name: &'k str, key: &'k str, outputs: &'k [PathBuf]) -> StageId<'k> {
        StageId { cache: self, name, key, outputs }
    }
}

impl Runner {
    /// A stage's section (as the cache holds it), skipping the work when
    /// fresh. The value handed on is always the one read from the section's
    /// JSON, so a fresh run and a resumed one see the same.
    pub(crate) fn stage<S: Serialize, H: serde::de::DeserializeOwned>(
        &mut self,
        id: StageId,
        compute: impl FnOnce() -> Result<S>,
    ) -> Result<H> {
        let t = StageClock::start();
        let name = id.name;
        let (v, skipped) = self.cached(id, compute)?;
        timed(&mut self.report, name, skipped, &t, ());
        stop_check(self.stop_after, name)?;
        Ok(v)
    }

    /// [`Runner::stage`] without the timing (for stages of several parts).
    pub(crate) fn cached<S: Serialize, H: serde::de::DeserializeOwned>(
        &mut self,
        id: StageId,
        compute: impl FnOnce() -> Result<S>,
    ) -> Result<(H, bool)> {
        let c = match id.cache {
            Cache::Scene => &self.cache,
            Cache::Result => &self.rcache,
        };
        if let Some(h) = c.fresh(id.name, id.key, id.outputs).and_then(|v| serde_json::from_value(v).ok()) {
            return Ok((h, true));
        }
        let v = serde_json::to_value(compute()?).expect("sections serialise");
        c.mark(id.name, id.key, &v)?;
        let h = serde_json::from_value(v)
            .map_err(|e| Error::Internal(format!("stage {}: its section does not read back: {e}", id.name)))?;
        Ok((h, false))
    }
}
