//! The one module that touches the YAML parser (`yaml_serde`, the YAML
//! organisation's maintained fork of the deprecated serde_yaml; kept behind
//! this wall so another parser could replace it). Turns parser errors into
//! located `ConfigIssue`s and finds the line of a dotted field path in block
//! YAML, so validation errors can point at a line too.

use crate::error::ConfigIssue;
use serde::de::DeserializeOwned;
use std::path::Path;

pub use yaml_serde::Value;

/// Deserialize `text` (from `file`) into `T`, locating any error.
pub fn parse<T: DeserializeOwned>(text: &str, file: &Path) -> Result<T, ConfigIssue> {
    yaml_serde::from_str(text).map_err(|e| issue_from(e, text, file, &[]))
}

/// Deserialize an already-parsed value; errors are located in `text` under
/// the path `prefix` (e.g. `overrides`).
pub fn from_value<T: DeserializeOwned>(v: Value, text: &str, file: &Path, prefix: &[&str]) -> Result<T, ConfigIssue> {
    // Deserialising a `Value` loses the field path in yaml_serde's messages;
    // going through text keeps it (`tsdf: unknown field …`), and the path is
    // then located in the user's file.
    let serialized = yaml_serde::to_string(&v).map_err(|e| ConfigIssue {
        file: file.to_path_buf(),
        line: None,
        column: None,
        field: prefix.join("."),
        message: e.to_string(),
    })?;
    yaml_serde::from_str(&serialized).map_err(|e| issue_from(e, text, file, prefix))
}

fn issue_from(e: yaml_serde::Error, text: &str, file: &Path, prefix: &[&str]) -> ConfigIssue {
    let raw = e.to_string();
    // yaml_serde appends " at line L column C"; we print the location up front.
    let message = match raw.find(" at line ") {
        Some(k) => raw[..k].to_string(),
        None => raw.clone(),
    };
    let field = field_of(&message);
    let duplicate = duplicate_field(&message);
    let (line, column) = match e.location() {
        _ if duplicate.is_some() => {
            let mut path: Vec<&str> = prefix.to_vec();
            path.extend(field.split('.').filter(|s| !s.is_empty()));
            path.push(duplicate.as_deref().unwrap_or_default());
            locate_nth(text, &path, 1).map_or((None, None), |(l, c)| (Some(l), Some(c)))
        }
        Some(loc) if prefix.is_empty() => (Some(loc.line()), Some(loc.column())),
        _ => {
            let mut path: Vec<&str> = prefix.to_vec();
            path.extend(field.split('.').filter(|s| !s.is_empty()));
            // For an unknown field, point at the unknown key itself.
            let unknown = unknown_field(&message);
            if let Some(u) = unknown.as_deref() {
                path.push(u);
            }
            match locate_prefix(text, &path) {
                Some((l, c)) => (Some(l), Some(c)),
                None => (None, None),
            }
        }
    };
    let full_field = {
        let mut p: Vec<String> = prefix.iter().map(|s| s.to_string()).collect();
        if !field.is_empty() {
            p.push(field.clone());
        }
        p.join(".")
    };
    let message = if !prefix.is_empty() && !field.is_empty() {
        format!("{}.{message}", prefix.join("."))
    } else if !prefix.is_empty() {
        format!("{}: {message}", prefix.join("."))
    } else {
        message
    };
    ConfigIssue { file: file.to_path_buf(), line, column, field: full_field, message }
}

/// yaml_serde prefixes messages with the dotted path of the failing value
/// (`tsdf.voxel_size_m: invalid type …`).
fn field_of(message: &str) -> String {
    match message.find(": ") {
        Some(k)
            if message[..k].chars().all(|c| c.is_alphanumeric() || c == '_' || c == '.' || c == '[' || c == ']') =>
        {
            message[..k].to_string()
        }
        _ => String::new(),
    }
}

fn duplicate_field(message: &str) -> Option<String> {
    let k = message.find("duplicate field `")? + "duplicate field `".len();
    let rest = &message[k..];
    Some(rest[..rest.find('`')?].to_string())
}

fn unknown_field(message: &str) -> Option<String> {
    let k = message.find("unknown field `")? + "unknown field `".len();
    let rest = &message[k..];
    Some(rest[..rest.find('`')?].to_string())
}

/// Line and column (1-based) of dotted `path` in block-style YAML, or of its
/// longest prefix that exists.
pub fn locate_prefix(text: &str, path: &[&str]) -> Option<(usize, usize)> {
    (1..=path.len()).rev().find_map(|n| locate(text, &path[..n]))
}

/// Line and column (1-based) where the key at `path` is written, for block
/// mappings and one-line flow mappings (`camera: {fx: 525}`).
pub fn locate(text: &str, path: &[&str]) -> Option<(usize, usize)> {
    locate_nth(text, path, 0)
}

/// [`locate`] for the key's occurrence after `skip` earlier ones (a
/// duplicate key is the second).
fn locate_nth(text: &str, path: &[&str], mut skip: usize) -> Option<(usize, usize)> {
    if path.is_empty() {
        return None;
    }
    let mut stack: Vec<(usize, String)> = Vec::new();
    for (n, raw) in text.lines().enumerate() {
        let content = raw.split(" #").next().unwrap_or("");
        let trimmed = content.trim_start();
        if trimmed.is_empty() || trimmed.starts_with('#') || trimmed.starts_with("---") {
            continue;
        }
        let indent = content.len() - trimmed.len();
        let Some(colon) = trimmed.find(':') else { continue };
        let key = trimmed[..colon].trim().trim_matches('"').trim_matches('\'').to_string();
        if key.is_empty() || key.contains(' ') && !key.starts_with('-') {
            continue;
        }
        while stack.last().is_some_and(|(i, _)| *i >= indent) {
            stack.pop();
        }
        stack.push((indent, key));
        let keys: Vec<&str> = stack.iter().map(|(_, k)| k.as_str()).collect();
        if keys == path {
            if skip == 0 {
                return Some((n + 1, indent + 1));
            }
            skip -= 1;
        }
        // One-line flow mapping: `key: {a: 1, b: 2}`.
        if keys.len() < path.len() && keys[..] == path[..keys.len()] && keys.len() + 1 == path.len() {
            let rest = &trimmed[colon + 1..];
            if let Some(open) = rest.find('{') {
                let want = path[keys.len()];
                let body = &rest[open + 1..];
                let mut offset = indent + colon + 1 + open + 1;
                for part in body.split(',') {
                    let k = part.split(':').next().unwrap_or("").trim().trim_start_matches('{');
                    if k == want {
                        let lead = part.len() - part.trim_start().len();
                        return Some((n + 1, offset + lead + 1));
                    }
                    offset += part.len() + 1;
                }
            }
        }
    }
    None
}

/// Deep-merge `over` into `base` (mappings merge key by key; anything else replaces).
pub fn merge(base: &mut Value, over: Value) {
    match (base, over) {
        (Value::Mapping(b), Value::Mapping(o)) => {
            for (k, v) in o {
                match b.get_mut(&k) {
                    Some(slot) => merge(slot, v),
                    None => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (slot, v) => *slot = v,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DOC: &str = "name: x\nsource:\n  synthetic:\n    seed: 3\n    camera: {fx: 500, fy: 501}\noverrides:\n  tsdf:\n    voxel_size_m: 0.01 # comment\n";

    #[test]
    fn locates_block_and_flow_keys() {
        assert_eq!(locate(DOC, &["source", "synthetic", "seed"]), Some((4, 5)));
        assert_eq!(locate(DOC, &["overrides", "tsdf", "voxel_size_m"]), Some((8, 5)));
        assert_eq!(locate(DOC, &["source", "synthetic", "camera", "fy"]), Some((5, 23)));
        assert_eq!(locate(DOC, &["tsdf"]), None);
        assert_eq!(locate_prefix(DOC, &["overrides", "tsdf", "missing"]), Some((7, 3)));
    }

    #[test]
    fn merges_nested_mappings() {
        let mut a: Value = yaml_serde::from_str("a: {b: 1, c: 2}\nd: 3").unwrap();
        merge(&mut a, yaml_serde::from_str("a: {c: 5}").unwrap());
        let want: Value = yaml_serde::from_str("a: {b: 1, c: 5}\nd: 3").unwrap();
        assert_eq!(a, want);
    }
}
