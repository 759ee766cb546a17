//! `report.json`: the machine-readable record every run writes beside its
//! outputs (stages with seconds, counts, quality figures). Later stages add
//! their sections; keys are stable for scripts.

use matchfuse::error::Result;
use serde::Serialize;
use std::path::Path;
use std::time::Instant;

#[derive(Debug, Clone, Serialize)]
pub struct StageTime {
    pub name: String,
    pub seconds: f64,
    /// The process's peak resident set while the stage ran (MiB; sampled
    /// every 20 ms; where `/proc` is there).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub peak_rss_mib: Option<f64>,
}

/// A stage's wall clock and memory: started when the stage starts (a new
/// window of `util::memory`'s resident-set sampler), read when it ends.
pub struct StageClock {
    start: Instant,
}

impl StageClock {
    pub fn start() -> Self {
        matchfuse::util::memory::restart_peak();
        StageClock { start: Instant::now() }
    }
}

#[derive(Debug, Clone, Default, Serialize)]
pub struct Report {
    pub scene: String,
    pub scene_file: String,
    pub matchfuse_version: String,
    pub source: serde_json::Value,
    pub stages: Vec<StageTime>,
    pub sections: serde_json::Map<String, serde_json::Value>,
}

impl Report {
    pub fn new(scene: &str, scene_file: &Path) -> Self {
        Report {
            scene: scene.into(),
            scene_file: scene_file.display().to_string(),
            matchfuse_version: env!("CARGO_PKG_VERSION").into(),
            ..Default::default()
        }
    }

    /// Record stage `name`, started at `clock`.
    pub fn stage(&mut self, name: &str, clock: &StageClock) {
        let seconds = clock.start.elapsed().as_secs_f64();
        let peak_rss_mib = matchfuse::util::memory::window_peak_bytes().map(|b| b as f64 / (1024.0 * 1024.0));
        self.stages.push(StageTime { name: name.into(), seconds, peak_rss_mib });
    }

    pub fn section(&mut self, key: &str, value: impl Serialize) {
        self.sections.insert(key.into(), serde_json::to_value(value).expect("report sections serialise"));
    }

    pub fn to_json(&self) -> serde_json::Value {
        let mut m = serde_json::Map::new();
        m.insert("scene".into(), self.scene.clone().into());
        m.insert("scene_file".into(), self.scene_file.clone().into());
        m.insert("matchfuse_version".into(), self.matchfuse_version.clone().into());
        m.insert("source".into(), self.source.clone());
        m.insert("stages".into(), serde_json::to_value(&self.stages).expect("stages"));
        for (k, v) in &self.sections {
            m.insert(k.clone(), v.clone());
        }
        serde_json::Value::Object(m)
    }

    /// Write atomically to `path`.
    pub fn write(&self, path: &Path) -> Result<()> {
        let text = serde_json::to_string_pretty(&self.to_json()).expect("report serialises");
        matchfuse::util::atomic::write_bytes(path, text.as_bytes())
    }
}
