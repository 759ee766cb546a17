//! `report.json` against its documented schema (`docs/report.schema.json`):
//! a small validator for the part of JSON Schema the file uses (`type`,
//! `properties`, `required`, `additionalProperties: false`, `items`). Every
//! pipeline run of the suite validates its report with [`assert_valid`];
//! the tests here show the validator and the schema can fail.

use serde_json::Value;

fn schema() -> Value {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/docs/report.schema.json");
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn type_ok(t: &str, v: &Value) -> bool {
    match t {
        "null" => v.is_null(),
        "boolean" => v.is_boolean(),
        "integer" => v.is_u64() || v.is_i64(),
        "number" => v.is_number(),
        "string" => v.is_string(),
        "array" => v.is_array(),
        "object" => v.is_object(),
        _ => panic!("schema type `{t}` not understood"),
    }
}

/// Every place where `v` breaks `s`, as `path: problem`.
fn violations(s: &Value, v: &Value, path: &str, out: &mut Vec<String>) {
    if let Some(t) = s.get("type") {
        let types: Vec<&str> = match t {
            Value::String(t) => vec![t.as_str()],
            Value::Array(ts) => ts.iter().filter_map(Value::as_str).collect(),
            _ => panic!("{path}: bad `type` in the schema"),
        };
        if !types.iter().any(|t| type_ok(t, v)) {
            out.push(format!("{path}: expected {types:?}, found {v}"));
            return;
        }
    }
    if let Value::Object(o) = v {
        let props = s.get("properties").and_then(Value::as_object);
        for k in s.get("required").and_then(Value::as_array).into_iter().flatten().filter_map(Value::as_str) {
            if !o.contains_key(k) {
                out.push(format!("{path}: required field `{k}` missing"));
            }
        }
        for (k, x) in o {
            match props.and_then(|p| p.get(k)) {
                Some(ps) => violations(ps, x, &format!("{path}.{k}"), out),
                None if s.get("additionalProperties") == Some(&Value::Bool(false)) => {
                    out.push(format!("{path}: field `{k}` is not in the schema"))
                }
                None => {}
            }
        }
    }
    if let (Value::Array(a), Some(items)) = (v, s.get("items")) {
        for (i, x) in a.iter().enumerate() {
            violations(items, x, &format!("{path}[{i}]"), out);
        }
    }
}

/// Panic with every violation when `report` does not follow the schema.
pub fn assert_valid(report: &Value) {
    let mut out = Vec::new();
    violations(&schema(), report, "report", &mut out);
    assert!(out.is_empty(), "report.json does not follow docs/report.schema.json:\n{}", out.join("\n"));
}

#[test]
fn the_schema_names_every_section_and_refuses_a_changed_report() {
    let s = schema();
    let sections = s["properties"].as_object().unwrap();
    for k in ["stages", "fragments", "matching", "ba", "refine", "fuse", "trajectory", "mesh", "registration"] {
        assert!(sections.contains_key(k), "section {k} undocumented");
        assert!(sections[k]["description"].is_string(), "section {k} without a description");
    }
    // A report of the shape the schema documents: the smallest one it accepts.
    let mut minimal = serde_json::Map::new();
    for k in s["required"].as_array().unwrap() {
        minimal.insert(k.as_str().unwrap().to_string(), Value::Null);
    }
    let mut out = Vec::new();
    violations(&s, &Value::Object(minimal.clone()), "report", &mut out);
    // Nulls where sections belong, a renamed section, a section missing: each is named.
    assert!(out.iter().any(|m| m.starts_with("report.ba: expected")), "{out:?}");
    minimal.remove("trajectory");
    minimal.insert("trajectroy".into(), Value::Null);
    out.clear();
    violations(&s, &Value::Object(minimal), "report", &mut out);
    assert!(out.iter().any(|m| m.contains("required field `trajectory` missing")), "{out:?}");
    assert!(out.iter().any(|m| m.contains("`trajectroy` is not in the schema")), "{out:?}");
}

#[test]
fn the_demo_and_redkitchen_reports_follow_the_schema() {
    for name in ["demo", "redkitchen-500"] {
        let text = std::fs::read_to_string(super::common::data(&format!("reports/{name}.json"))).unwrap();
        assert_valid(&serde_json::from_str(&text).unwrap());
    }
}
