//! Configuration: scene files and pipeline configs, parsed raw with
//! `deny_unknown_fields`, then validated into a resolved [`Scene`] in a
//! second step. Every problem is reported at once, each naming the file,
//! line and column, the field, the value and the rule.

pub mod pipeline;
pub mod scene;
pub mod validate;
pub mod yaml;

pub use pipeline::PipelineConfig;
pub use scene::{SceneFile, SourceSpec, SynthSpec};

use crate::datasets::Layout;
use crate::error::{ConfigErrors, ConfigIssue, Error, Result};
use crate::geometry::Intrinsics;
use std::path::{Path, PathBuf};
use validate::{Checker, Violation};

/// Where the frames of a scene come from, with paths resolved.
#[derive(Debug, Clone, PartialEq)]
pub enum Source {
    Dataset {
        path: PathBuf,
        layout: Option<Layout>,
    },
    /// A synthetic scene, written to `dir` when not yet on disk.
    Synthetic {
        spec: Box<SynthSpec>,
        dir: PathBuf,
    },
}

/// A loaded, validated scene.
#[derive(Debug, Clone)]
pub struct Scene {
    pub name: String,
    pub file: PathBuf,
    pub source: Source,
    pub intrinsics: Option<scene::IntrinsicsSpec>,
    pub frames: scene::FrameRange,
    pub output: PathBuf,
    pub pipeline: PipelineConfig,
    /// The pipeline file, or `<built-in>`.
    pub pipeline_file: PathBuf,
}

impl Scene {
    /// The camera override as intrinsics (size filled from the data).
    pub fn intrinsics_override(&self) -> Option<Intrinsics> {
        self.intrinsics.map(|k| Intrinsics { width: 0, height: 0, fx: k.fx, fy: k.fy, cx: k.cx, cy: k.cy })
    }
}

fn resolve(base: &Path, p: &Path) -> PathBuf {
    if p.is_absolute() {
        normalize(p)
    } else {
        normalize(&base.join(p))
    }
}

/// Collapse `.` and `dir/..` lexically (`scenes/../out` → `out`).
pub fn normalize(p: &Path) -> PathBuf {
    use std::path::Component;
    let mut out: Vec<Component> = Vec::new();
    for c in p.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => match out.last() {
                Some(Component::Normal(_)) => {
                    out.pop();
                }
                Some(Component::RootDir) | Some(Component::Prefix(_)) => {}
                _ => out.push(c),
            },
            other => out.push(other),
        }
    }
    if out.is_empty() {
        PathBuf::from(".")
    } else {
        out.iter().collect()
    }
}

fn read_config_text(path: &Path) -> Result<String> {
    match std::fs::read(path) {
        Ok(b) => String::from_utf8(b).map_err(|_| Error::input(path, "expected a UTF-8 YAML file")),
        Err(e) => Err(Error::io(path, e)),
    }
}

/// Attach file/line/column to rule violations of one document.
pub(crate) fn located(violations: Vec<Violation>, file: &Path, text: &str, prefix: &[&str]) -> Vec<ConfigIssue> {
    violations
        .into_iter()
        .map(|v| {
            let mut path: Vec<&str> = prefix.to_vec();
            path.extend(v.field.split('.'));
            let loc = yaml::locate_prefix(text, &path);
            ConfigIssue {
                file: file.to_path_buf(),
                line: loc.map(|l| l.0),
                column: loc.map(|l| l.1),
                field: v.field.clone(),
                message: v.message(),
            }
        })
        .collect()
}

/// Load and validate a pipeline config file on its own.
pub fn load_pipeline(path: &Path) -> Result<PipelineConfig> {
    let text = read_config_text(path)?;
    let cfg: PipelineConfig = yaml::parse(&text, path).map_err(|i| ConfigErrors(vec![i]))?;
    let mut c = Checker::new("");
    cfg.check(&mut c);
    if c.violations.is_empty() {
        Ok(cfg)
    } else {
        Err(ConfigErrors(located(c.violations, path, &text, &[])).into())
    }
}

/// Load a scene file, its pipeline config and overrides, and validate all.
pub fn load_scene(path: &Path) -> Result<Scene> {
    let text = read_config_text(path)?;
    let raw: SceneFile = yaml::parse(&text, path).map_err(|i| ConfigErrors(vec![i]))?;
    let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
    let mut issues = Vec::new();

    // The pipeline document: a file or the built-in default.
    let (pipeline_file, ptext) = match &raw.pipeline {
        Some(p) => {
            let pf = resolve(&base, p);
            match read_config_text(&pf) {
                Ok(t) => (pf, t),
                Err(e) => {
                    let loc = yaml::locate(&text, &["pipeline"]);
                    return Err(ConfigErrors(vec![ConfigIssue {
                        file: path.to_path_buf(),
                        line: loc.map(|l| l.0),
                        column: loc.map(|l| l.1),
                        field: "pipeline".into(),
                        message: format!("pipeline = {}: cannot read the pipeline config ({e})", p.display()),
                    }])
                    .into());
                }
            }
        }
        None => (PathBuf::from("<built-in configs/default.yaml>"), pipeline::DEFAULT_PIPELINE_YAML.to_string()),
    };
    // Parse the file alone first so its own errors point into it.
    let _: PipelineConfig = yaml::parse(&ptext, &pipeline_file).map_err(|i| ConfigErrors(vec![i]))?;
    let mut pvalue: yaml::Value = yaml::parse(&ptext, &pipeline_file).map_err(|i| ConfigErrors(vec![i]))?;
    let overridden = raw.overrides.clone().filter(|v| !v.is_null());
    if let Some(o) = overridden.clone() {
        yaml::merge(&mut pvalue, o);
    }
    let pipeline: PipelineConfig =
        yaml::from_value(pvalue, &text, path, &["overrides"]).map_err(|i| ConfigErrors(vec![i]))?;

    // Rules: scene fields located in the scene; pipeline fields in the
    // scene's overrides when set there, else in the pipeline file.
    let mut c = Checker::new("");
    raw.check(&mut c);
    issues.extend(located(c.violations, path, &text, &[]));
    let mut c = Checker::new("");
    pipeline.check(&mut c);
    for v in c.violations {
        let keys: Vec<&str> = std::iter::once("overrides").chain(v.field.split('.')).collect();
        if overridden.is_some() && yaml::locate(&text, &keys).is_some() {
            issues.extend(located(vec![v], path, &text, &["overrides"]));
        } else {
            issues.extend(located(vec![v], &pipeline_file, &ptext, &[]));
        }
    }

    let name = raw.name.clone().unwrap_or_else(|| {
        path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "scene".into())
    });
    let output = raw.output.as_ref().map(|o| resolve(&base, o)).unwrap_or_else(|| PathBuf::from("out").join(&name));
    let source = match (&raw.source.dataset, &raw.source.synthetic) {
        (Some(d), None) => {
            let p = resolve(&base, &d.path);
            if !d.path.as_os_str().is_empty() && !p.is_dir() {
                let loc = yaml::locate(&text, &["source", "dataset", "path"]);
                issues.push(ConfigIssue {
                    file: path.to_path_buf(),
                    line: loc.map(|l| l.0),
                    column: loc.map(|l| l.1),
                    field: "source.dataset.path".into(),
                    message: format!(
                        "source.dataset.path = {}: no such folder ({} from the scene file's folder)",
                        d.path.display(),
                        p.display()
                    ),
                });
            }
            Source::Dataset { path: p, layout: d.layout }
        }
        (None, Some(s)) => {
            let dir = s.out.as_ref().map(|o| resolve(&base, o)).unwrap_or_else(|| output.join("sequence"));
            Source::Synthetic { spec: Box::new(s.clone()), dir }
        }
        // Reported by the `source` rule above.
        _ => Source::Dataset { path: PathBuf::new(), layout: None },
    };
    if !issues.is_empty() {
        return Err(ConfigErrors(issues).into());
    }
    Ok(Scene {
        name,
        file: path.to_path_buf(),
        source,
        intrinsics: raw.intrinsics,
        frames: raw.frames,
        output,
        pipeline,
        pipeline_file,
    })
}
