//! NPY output (NumPy format 1.0, C order): similarity matrices, label images and other arrays for
//! analysis in Python (`numpy.load`). Writing only; nothing in strainmatch reads NPY.

use std::io::Write;
use std::path::Path;

/// The complete NPY byte stream for a `rows × cols` array of `descr` (`'<f8'`, `'|u1'`) items.
fn npy_header(descr: &str, rows: usize, cols: usize) -> Vec<u8> {
    let dict = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': ({rows}, {cols}), }}");
    // Magic (6) + version (2) + header length (2) + dict + padding + '\n', a multiple of 64 as numpy writes it.
    let unpadded = 10 + dict.len() + 1;
    let total = unpadded.div_ceil(64) * 64;
    let mut h = Vec::with_capacity(total);
    h.extend_from_slice(b"\x93NUMPY\x01\x00");
    h.extend_from_slice(&((total - 10) as u16).to_le_bytes());
    h.extend_from_slice(dict.as_bytes());
    h.resize(total - 1, b' ');
    h.push(b'\n');
    h
}

fn check_len(rows: usize, cols: usize, len: usize) -> std::io::Result<()> {
    if rows.checked_mul(cols) != Some(len) {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("npy: {len} values do not make a {rows} x {cols} array"),
        ));
    }
    Ok(())
}

/// Writes the `f64` array encoding for `data` (row-major, `rows × cols`) to `w`.
pub fn encode_npy_f64(w: &mut impl Write, rows: usize, cols: usize, data: &[f64]) -> std::io::Result<()> {
    check_len(rows, cols, data.len())?;
    let mut w = std::io::BufWriter::new(w);
    w.write_all(&npy_header("<f8", rows, cols))?;
    for x in data {
        w.write_all(&x.to_le_bytes())?;
    }
    w.flush()
}

/// Writes the `u8` array encoding for `data` (row-major, `rows × cols`) to `w`.
pub fn encode_npy_u8(w: &mut impl Write, rows: usize, cols: usize, data: &[u8]) -> std::io::Result<()> {
    check_len(rows, cols, data.len())?;
    w.write_all(&npy_header("|u1", rows, cols))?;
    w.write_all(data)
}

/// Writes a `rows × cols` `float64` array (row-major `data`) to the file `path`.
pub fn write_npy_f64(path: &Path, rows: usize, cols: usize, data: &[f64]) -> std::io::Result<()> {
    check_len(rows, cols, data.len())?;
    encode_npy_f64(&mut std::fs::File::create(path)?, rows, cols, data)
}

/// Writes a `rows × cols` `uint8` array (row-major `data`) to the file `path`.
pub fn write_npy_u8(path: &Path, rows: usize, cols: usize, data: &[u8]) -> std::io::Result<()> {
    check_len(rows, cols, data.len())?;
    encode_npy_u8(&mut std::fs::File::create(path)?, rows, cols, data)
}
