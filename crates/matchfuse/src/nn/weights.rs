//! The matchfuse weights format (`.mfnet`), little-endian:
//!
//! ```text
//! 8 bytes   magic "MFNET001"
//! u32       header length H
//! H bytes   UTF-8 JSON header:
//!           {"architecture": "3dmatch", "width": 0.25,
//!            "channels": [16, 16, 32, 32, 64, 64, 128, 128],
//!            "layout": "f32le oidhw+bias",
//!            "frame": "camera" | "lrf",   (patch orientation; absent = camera)
//!            "provenance": {"data": …, "iterations": …, "seed": …, "note": …}}
//! then, for each of the 8 convolutions in order: the weights as f32 in
//! [out channel][in channel][kz][ky][kx] order (PyTorch's Conv3d and
//! Marvin's order), then the `out channel` biases.
//! ```
//!
//! Readers check the magic, the architecture, that the layers take a 30³
//! patch to 1³ (channels 1 → c1 → …, kernel 3³, the pools) and that the
//! byte count is exact.

use super::layers::Conv3;
use super::{Network, Provenance};
use crate::error::{Error, Result};
use std::path::Path;

const MAGIC: &[u8; 8] = b"MFNET001";

#[derive(serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct Header {
    architecture: String,
    width: f64,
    channels: Vec<usize>,
    layout: String,
    /// Patch orientation; files without it are camera-aligned.
    #[serde(default)]
    frame: super::PatchFrame,
    #[serde(default = "paper_pools")]
    pools: Vec<usize>,
    #[serde(default)]
    patch: super::PatchSpec,
    provenance: Provenance,
}

fn paper_pools() -> Vec<usize> {
    super::PAPER_POOLS.to_vec()
}

/// Serialise `net` into the `.mfnet` byte layout.
pub fn to_bytes(net: &Network) -> Vec<u8> {
    let header = Header {
        architecture: "3dmatch".into(),
        width: net.width,
        channels: net.convs.iter().map(|c| c.cout).collect(),
        layout: "f32le oidhw+bias".into(),
        frame: net.frame,
        pools: net.pools.clone(),
        patch: net.patch,
        provenance: net.provenance.clone(),
    };
    let json = serde_json::to_vec(&header).expect("header serialises");
    let mut out = Vec::with_capacity(12 + json.len() + 4 * net.params());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&(json.len() as u32).to_le_bytes());
    out.extend_from_slice(&json);
    for c in &net.convs {
        for_each_oidhw(c, |i| out.extend_from_slice(&c.w[i].to_le_bytes()));
        for b in &c.b {
            out.extend_from_slice(&b.to_le_bytes());
        }
    }
    out
}

/// Visit the weight indices of `c` in [out][in][kz][ky][kx] order.
pub fn for_each_oidhw(c: &Conv3, mut f: impl FnMut(usize)) {
    for co in 0..c.cout {
        for ci in 0..c.cin {
            for kz in 0..3 {
                for ky in 0..3 {
                    for kx in 0..3 {
                        f(c.weight_index(co, ci, kz, ky, kx));
                    }
                }
            }
        }
    }
}

/// Parse `.mfnet` bytes; `source` names the file in errors.
pub fn from_bytes(bytes: &[u8], source: &Path) -> Result<Network> {
    let bad = |msg: String| Error::input(source, msg);
    if bytes.len() < 12 || &bytes[..8] != MAGIC {
        return Err(bad("not a matchfuse weights file (expected the magic bytes `MFNET001`)".into()));
    }
    let h = u32::from_le_bytes(bytes[8..12].try_into().unwrap()) as usize;
    let json = bytes.get(12..12 + h).ok_or_else(|| bad(format!("header of {h} bytes runs past the end")))?;
    let header: Header = serde_json::from_slice(json).map_err(|e| bad(format!("weights header: {e}")))?;
    if header.architecture != "3dmatch" {
        return Err(bad(format!("architecture `{}`, expected `3dmatch`", header.architecture)));
    }
    if header.layout != "f32le oidhw+bias" {
        return Err(bad(format!("layout `{}`, expected `f32le oidhw+bias`", header.layout)));
    }
    if header.channels.contains(&0) {
        return Err(bad(format!("channels {:?}: expected positive counts", header.channels)));
    }
    super::layer_sides(header.channels.len(), &header.pools)
        .map_err(|e| bad(format!("channels {:?} with pools {:?}: {e}", header.channels, header.pools)))?;
    let p = header.patch;
    if !(p.voxel_m.is_finite() && p.voxel_m > 0.0 && p.density_m.is_finite() && p.density_m >= 0.0) {
        return Err(bad(format!("patch {p:?}: expected voxel_m > 0 and density_m ≥ 0")));
    }
    // The parameter count from the header alone, checked against the body
    // before any layer is allocated.
    let mut need = Some(0usize);
    let mut cin = 1usize;
    for &cout in &header.channels {
        let layer = cin.checked_mul(cout).and_then(|w| w.checked_mul(27)).and_then(|w| w.checked_add(cout));
        need = need.zip(layer).and_then(|(a, b)| a.checked_add(b));
        cin = cout;
    }
    let need = need.and_then(|n| n.checked_mul(4)).unwrap_or(usize::MAX);
    let body = &bytes[12 + h..];
    if body.len() != need {
        return Err(bad(format!(
            "{} bytes of weights, expected {need} for channels {:?}",
            body.len(),
            header.channels
        )));
    }
    let mut convs = Vec::with_capacity(header.channels.len());
    let mut cin = 1;
    for &cout in &header.channels {
        convs.push(Conv3::zeros(cin, cout));
        cin = cout;
    }
    let mut floats = body.chunks_exact(4).map(|b| f32::from_le_bytes(b.try_into().unwrap()));
    for c in &mut convs {
        let mut idx = Vec::with_capacity(c.w.len());
        for_each_oidhw(c, |i| idx.push(i));
        for i in idx {
            c.w[i] = floats.next().unwrap();
        }
        for b in &mut c.b {
            *b = floats.next().unwrap();
        }
    }
    if let Some(i) = convs.iter().flat_map(|c| c.w.iter().chain(&c.b)).position(|v| !v.is_finite()) {
        return Err(bad(format!("parameter {i} is not finite")));
    }
    Ok(Network {
        width: header.width,
        frame: header.frame,
        pools: header.pools,
        patch: header.patch,
        convs,
        provenance: header.provenance,
    })
}

/// Write `net` to `path` atomically.
pub fn save(net: &Network, path: &Path) -> Result<()> {
    crate::util::atomic::write_bytes(path, &to_bytes(net))
}

/// Read weights from `path`: the `.mfnet` format, or a Marvin snapshot
/// (`.marvin`, the original 3DMatch release) recognised by its layout.
pub fn load(path: &Path) -> Result<Network> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    if bytes.starts_with(MAGIC) {
        from_bytes(&bytes, path)
    } else {
        super::marvin::from_bytes(&bytes, path)
    }
}
