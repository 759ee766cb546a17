//! Rule checking that collects every violation (field, value, rule) instead
//! of stopping at the first, in the form `fragment.frames = 0: must be >= 2`.

use std::fmt::Display;

#[derive(Debug, Clone, PartialEq)]
pub struct Violation {
    /// Dotted path of the field inside its document (scene or pipeline).
    pub field: String,
    pub value: String,
    pub rule: String,
}

impl Violation {
    pub fn message(&self) -> String {
        format!("{} = {}: {}", self.field, self.value, self.rule)
    }
}

/// Accumulates violations under a field prefix.
#[derive(Debug, Default)]
pub struct Checker {
    prefix: String,
    pub violations: Vec<Violation>,
}

impl Checker {
    pub fn new(prefix: &str) -> Self {
        Checker { prefix: prefix.to_string(), violations: Vec::new() }
    }

    fn path(&self, field: &str) -> String {
        if self.prefix.is_empty() {
            field.to_string()
        } else {
            format!("{}.{field}", self.prefix)
        }
    }

    /// Record a violation of `rule` unless `ok`.
    pub fn rule(&mut self, ok: bool, field: &str, value: impl Display, rule: impl Into<String>) {
        if !ok {
            self.violations.push(Violation { field: self.path(field), value: value.to_string(), rule: rule.into() });
        }
    }

    pub fn at_least<T: PartialOrd + Display + Copy>(&mut self, field: &str, value: T, min: T) {
        self.rule(value >= min, field, value, format!("must be >= {min}"));
    }

    pub fn positive(&mut self, field: &str, value: f64) {
        self.rule(value > 0.0 && value.is_finite(), field, value, "must be > 0");
    }

    pub fn in_range<T: PartialOrd + Display + Copy>(&mut self, field: &str, value: T, lo: T, hi: T) {
        self.rule(value >= lo && value <= hi, field, value, format!("must be in [{lo}, {hi}]"));
    }

    /// `value` (of `field`) must be below `other` (of `other_field`, a
    /// field of this section).
    pub fn below(&mut self, field: &str, value: f64, other_field: &str, other: f64) {
        let rule = format!("must be < {} ({other})", self.path(other_field));
        self.rule(value < other, field, value, rule);
    }

    /// `value` (of `field`) must be above `other` (of `other_field`).
    pub fn above(&mut self, field: &str, value: f64, other_field: &str, other: f64) {
        let rule = format!("must be > {} ({other})", self.path(other_field));
        self.rule(value > other, field, value, rule);
    }

    /// Check a nested section with its own prefix.
    pub fn section(&mut self, name: &str, f: impl FnOnce(&mut Checker)) {
        let mut sub = Checker::new(&self.path(name));
        f(&mut sub);
        self.violations.extend(sub.violations);
    }
}
