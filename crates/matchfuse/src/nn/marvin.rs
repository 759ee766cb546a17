//! Reader (and, for tests, writer) of Marvin weight snapshots — the format
//! of the original 3DMatch release (`3dmatch-weights-snapshot-137000.marvin`),
//! from Marvin's public tensor I/O (`Tensor::read` / `writeTensors`): the
//! file is a sequence of tensors, each
//!
//! ```text
//! u8   type id (0 = half, 1 = float, 2 = double)
//! u32  size of one element in bytes (2, 4 or 8)
//! i32  name length, then the name's bytes (the layer name)
//! i32  number of dimensions, then the dimensions as i32
//! ...  the elements, little-endian, row-major
//! ```
//!
//! A convolution contributes its weights `[out][in][kz][ky][kx]` and then
//! its bias (`out` elements, any shape such as `[1][out][1][1][1]`), both
//! under the layer's name. Tensors of other layers (none have weights in
//! 3DMatch's net) are rejected with the name of the first one found.

use super::layers::Conv3;
use super::weights::for_each_oidhw;
use super::{Network, Provenance, BASE_CHANNELS};
use crate::error::{Error, Result};
use std::path::Path;

/// One tensor of a Marvin file.
#[derive(Debug, Clone, PartialEq)]
pub struct Tensor {
    pub name: String,
    pub dims: Vec<usize>,
    pub data: Vec<f32>,
}

/// IEEE half → f32.
fn half_to_f32(h: u16) -> f32 {
    let sign = ((h >> 15) as u32) << 31;
    let exp = ((h >> 10) & 0x1f) as u32;
    let man = (h & 0x3ff) as u32;
    let bits = if exp == 0 {
        if man == 0 {
            sign
        } else {
            // Subnormal: normalise.
            let mut e = 127 - 15 + 1;
            let mut m = man;
            while m & 0x400 == 0 {
                m <<= 1;
                e -= 1;
            }
            sign | ((e as u32) << 23) | ((m & 0x3ff) << 13)
        }
    } else if exp == 31 {
        sign | 0x7f80_0000 | (man << 13)
    } else {
        sign | ((exp + 127 - 15) << 23) | (man << 13)
    };
    f32::from_bits(bits)
}

/// Parse every tensor of a Marvin file.
pub fn read_tensors(bytes: &[u8], source: &Path) -> Result<Vec<Tensor>> {
    let mut at = 0usize;
    let mut out = Vec::new();
    let bad = |at: usize, msg: String| Error::input(source, format!("Marvin tensor file, byte {at}: {msg}"));
    let take = |at: &mut usize, n: usize| -> Result<&[u8]> {
        let s = at
            .checked_add(n)
            .and_then(|end| bytes.get(*at..end))
            .ok_or_else(|| bad(*at, format!("expected {n} more bytes, the file ends")))?;
        *at += n;
        Ok(s)
    };
    while at < bytes.len() {
        let start = at;
        let type_id = take(&mut at, 1)?[0];
        let size = u32::from_le_bytes(take(&mut at, 4)?.try_into().unwrap()) as usize;
        match (type_id, size) {
            (0, 2) | (1, 4) | (2, 8) => {}
            _ => {
                return Err(bad(
                    start,
                    format!(
                    "type id {type_id} with {size}-byte elements; expected half (0, 2), float (1, 4) or double (2, 8)"
                ),
                ))
            }
        }
        let name_len = i32::from_le_bytes(take(&mut at, 4)?.try_into().unwrap());
        if !(0..=4096).contains(&name_len) {
            return Err(bad(at - 4, format!("name length {name_len}")));
        }
        let name = String::from_utf8_lossy(take(&mut at, name_len as usize)?).into_owned();
        let nd = i32::from_le_bytes(take(&mut at, 4)?.try_into().unwrap());
        if !(0..=8).contains(&nd) {
            return Err(bad(at - 4, format!("tensor `{name}` has {nd} dimensions")));
        }
        let mut dims = Vec::with_capacity(nd as usize);
        for _ in 0..nd {
            let d = i32::from_le_bytes(take(&mut at, 4)?.try_into().unwrap());
            if d < 0 {
                return Err(bad(at - 4, format!("tensor `{name}` has a negative dimension {d}")));
            }
            dims.push(d as usize);
        }
        // Checked: dimensions multiplying past usize are as wrong as a short file.
        let bytes_needed = dims.iter().try_fold(size, |acc, &d| acc.checked_mul(d));
        let raw = take(&mut at, bytes_needed.unwrap_or(usize::MAX))?;
        let data = match size {
            2 => raw.chunks_exact(2).map(|b| half_to_f32(u16::from_le_bytes([b[0], b[1]]))).collect(),
            4 => raw.chunks_exact(4).map(|b| f32::from_le_bytes(b.try_into().unwrap())).collect(),
            _ => raw.chunks_exact(8).map(|b| f64::from_le_bytes(b.try_into().unwrap()) as f32).collect(),
        };
        out.push(Tensor { name, dims, data });
    }
    Ok(out)
}

/// Write tensors in Marvin's layout (float elements).
pub fn write_tensors(tensors: &[Tensor]) -> Vec<u8> {
    let mut out = Vec::new();
    for t in tensors {
        out.push(1u8);
        out.extend_from_slice(&4u32.to_le_bytes());
        out.extend_from_slice(&(t.name.len() as i32).to_le_bytes());
        out.extend_from_slice(t.name.as_bytes());
        out.extend_from_slice(&(t.dims.len() as i32).to_le_bytes());
        for &d in &t.dims {
            out.extend_from_slice(&(d as i32).to_le_bytes());
        }
        for v in &t.data {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    out
}

/// The network's weights as Marvin tensors (layers `conv1` … `conv8`).
pub fn to_tensors(net: &Network) -> Vec<Tensor> {
    let mut out = Vec::new();
    for (i, c) in net.convs.iter().enumerate() {
        let mut w = Vec::with_capacity(c.w.len());
        for_each_oidhw(c, |k| w.push(c.w[k]));
        let name = format!("conv{}", i + 1);
        out.push(Tensor { name: name.clone(), dims: vec![c.cout, c.cin, 3, 3, 3], data: w });
        out.push(Tensor { name, dims: vec![1, c.cout, 1, 1, 1], data: c.b.clone() });
    }
    out
}

/// Build the network from a Marvin snapshot's bytes.
pub fn from_bytes(bytes: &[u8], source: &Path) -> Result<Network> {
    let tensors = read_tensors(bytes, source)?;
    let bad = |msg: String| Error::input(source, msg);
    if tensors.len() != 16 {
        return Err(bad(format!(
            "{} tensors; a 3DMatch snapshot holds 16 (weights and bias of 8 convolutions)",
            tensors.len()
        )));
    }
    let mut convs = Vec::with_capacity(8);
    let mut cin = 1;
    for pair in tensors.chunks_exact(2) {
        let (w, b) = (&pair[0], &pair[1]);
        if w.dims.len() != 5 || w.dims[2..] != [3, 3, 3] || w.dims[1] != cin {
            return Err(bad(format!(
                "tensor `{}` has dimensions {:?}; expected [out, {cin}, 3, 3, 3]",
                w.name, w.dims
            )));
        }
        let cout = w.dims[0];
        if b.name != w.name || b.data.len() != cout {
            return Err(bad(format!("tensor `{}` ({:?}) should be the {cout} biases of `{}`", b.name, b.dims, w.name)));
        }
        let mut c = Conv3::zeros(cin, cout);
        let mut src = w.data.iter();
        let mut idx = Vec::with_capacity(c.w.len());
        for_each_oidhw(&c, |k| idx.push(k));
        for k in idx {
            c.w[k] = *src.next().unwrap();
        }
        c.b.copy_from_slice(&b.data);
        convs.push(c);
        cin = cout;
    }
    let width = convs[0].cout as f64 / BASE_CHANNELS[0] as f64;
    let provenance = Provenance {
        data: format!("Marvin snapshot {}", source.display()),
        note: "imported from the Marvin tensor format".into(),
        ..Default::default()
    };
    Ok(Network {
        width,
        frame: super::PatchFrame::Camera,
        pools: super::PAPER_POOLS.to_vec(),
        patch: super::PatchSpec::default(),
        convs,
        provenance,
    })
}
