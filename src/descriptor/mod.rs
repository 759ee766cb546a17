//! Local geometric descriptors: the 3DMatch network on TDF patches and the
//! hand-crafted baselines (FPFH, spin images), behind one interface.

pub mod data;
pub mod handcrafted;
pub mod lrf;
pub mod metric;
pub mod patch;
pub mod tdf;

/// A local descriptor method.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    ThreeDMatch,
    Fpfh,
    Spin,
}

impl Method {
    pub const ALL: [Method; 3] = [Method::ThreeDMatch, Method::Fpfh, Method::Spin];

    pub fn name(self) -> &'static str {
        match self {
            Method::ThreeDMatch => "3dmatch",
            Method::Fpfh => "fpfh",
            Method::Spin => "spin",
        }
    }

    pub fn parse(s: &str) -> Option<Method> {
        Method::ALL.into_iter().find(|m| m.name() == s)
    }
}

/// Parse a comma-split method list (command-line `--methods`).
pub fn parse_methods(names: &[String]) -> crate::Result<Vec<Method>> {
    names
        .iter()
        .map(|m| {
            Method::parse(m.trim()).ok_or_else(|| {
                crate::Error::Usage(format!("--methods: unknown method `{m}`, expected 3dmatch, fpfh or spin"))
            })
        })
        .collect()
}
