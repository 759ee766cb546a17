//! NumPy's `.npy` format (version 1.0), written: the arrays `matchfuse
//! describe` hands to Python and to anything else that reads `numpy.load`.
//! A header `{'descr': '<f4', 'fortran_order': False, 'shape': (…), }`
//! padded with spaces to a multiple of 64 bytes, then the data row-major,
//! little-endian.

use std::io::Write;

/// An element type `.npy` can name.
pub trait NpyElement: Copy {
    const DESCR: &'static str;
    fn write_le(self, w: &mut dyn Write) -> std::io::Result<()>;
}

impl NpyElement for f32 {
    const DESCR: &'static str = "<f4";
    fn write_le(self, w: &mut dyn Write) -> std::io::Result<()> {
        w.write_all(&self.to_le_bytes())
    }
}

impl NpyElement for f64 {
    const DESCR: &'static str = "<f8";
    fn write_le(self, w: &mut dyn Write) -> std::io::Result<()> {
        w.write_all(&self.to_le_bytes())
    }
}

/// The header of an array of `shape` (its product must equal the data's length).
fn header(descr: &str, shape: &[usize]) -> Vec<u8> {
    let dims = match shape {
        [n] => format!("({n},)"),
        _ => format!("({})", shape.iter().map(|d| d.to_string()).collect::<Vec<_>>().join(", ")),
    };
    let mut h = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {dims}, }}");
    // Magic (6) + version (2) + length (2) + header + '\n', a multiple of 64.
    let used = 10 + h.len() + 1;
    h.push_str(&" ".repeat((64 - used % 64) % 64));
    h.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(h.len() as u16).to_le_bytes());
    out.extend_from_slice(h.as_bytes());
    out
}

/// Write `data` (row-major) as an array of `shape`.
pub fn write_npy<T: NpyElement>(w: &mut dyn Write, shape: &[usize], data: &[T]) -> std::io::Result<()> {
    let n: usize = shape.iter().product();
    if n != data.len() {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("npy: shape {shape:?} holds {n} values, given {}", data.len()),
        ));
    }
    w.write_all(&header(T::DESCR, shape))?;
    let mut buf = std::io::BufWriter::new(w);
    for &v in data {
        v.write_le(&mut buf)?;
    }
    buf.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_is_padded_to_64_and_names_shape_and_type() {
        let mut out = Vec::new();
        write_npy(&mut out, &[2, 3], &[1f32, 2.0, 3.0, 4.0, 5.0, 6.0]).unwrap();
        let hlen = u16::from_le_bytes([out[8], out[9]]) as usize;
        assert_eq!((10 + hlen) % 64, 0);
        let h = std::str::from_utf8(&out[10..10 + hlen]).unwrap();
        assert!(h.starts_with("{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }"), "{h}");
        assert!(h.ends_with('\n'));
        assert_eq!(out.len(), 10 + hlen + 24);
        assert_eq!(f32::from_le_bytes(out[10 + hlen + 20..].try_into().unwrap()), 6.0);
        let mut one = Vec::new();
        write_npy(&mut one, &[3], &[1f64, 2.0, 3.0]).unwrap();
        let hlen = u16::from_le_bytes([one[8], one[9]]) as usize;
        assert!(std::str::from_utf8(&one[10..10 + hlen])
            .unwrap()
            .contains("'descr': '<f8', 'fortran_order': False, 'shape': (3,), }"));
        assert_eq!(one.len(), 10 + hlen + 24);
        assert!(write_npy(&mut Vec::new(), &[2, 2], &[1f32]).is_err());
    }
}
