//! NPY arrays (NumPy's `.npy`), read through the `npyz` crate.
//!
//! Plain numeric dtypes only (`b`/`i`/`u`/`f` of either byte order), C or Fortran order;
//! pickled object arrays, structured, string and complex dtypes are refused. The data size
//! is checked against the file before a value is read, so a header that declares a huge
//! shape cannot make the reader allocate it.
use super::{FormatError, FormatResult};
use npyz::{DType, NpyFile, NpyHeader, Order, TypeChar};
use std::path::Path;

/// A numeric array as f64, in C (row-major) order whatever the file's order.
#[derive(Debug, Clone, PartialEq)]
pub struct Array {
    pub shape: Vec<usize>,
    pub data: Vec<f64>,
}

/// Reads a numeric NPY array.
pub fn read(path: &Path, bytes: &[u8]) -> FormatResult<Array> {
    let mut rest: &[u8] = bytes;
    let header = NpyHeader::from_reader(&mut rest)
        .map_err(|e| FormatError::byte(path, 0, format!("not a readable NPY header: {e}")))?;
    let data_offset = bytes.len() - rest.len();
    let file = NpyFile::with_header(header, rest);
    if file.uses_pickled_array() {
        return Err(FormatError::byte(
            path,
            0,
            "the array holds Python objects (pickle): only numeric arrays are read",
        ));
    }
    let ts = match file.dtype() {
        DType::Plain(ts) => ts,
        other => {
            return Err(FormatError::byte(path, 0, format!("dtype {} is not a plain numeric type", other.descr())))
        }
    };
    let size = ts.num_bytes().unwrap_or(0);
    let ok = match ts.type_char() {
        TypeChar::Float => size == 4 || size == 8,
        TypeChar::Int | TypeChar::Uint => matches!(size, 1 | 2 | 4 | 8),
        TypeChar::Bool => size == 1,
        _ => false,
    };
    if !ok {
        return Err(FormatError::byte(
            path,
            0,
            format!("dtype `{ts}` is not a numeric type this reader takes (f4, f8, i1–i8, u1–u8, b1)"),
        ));
    }
    let shape: Vec<usize> = file.shape().iter().map(|&s| s as usize).collect();
    let n = shape.iter().try_fold(1usize, |a, &s| a.checked_mul(s));
    let have = bytes.len() - data_offset;
    let n = match n.and_then(|n| n.checked_mul(size).map(|b| (n, b))) {
        Some((n, b)) if b <= have => n,
        _ => {
            return Err(FormatError::byte(
                path,
                bytes.len(),
                format!(
                    "truncated: shape {shape:?} of {size}-byte values needs more than the {have} data bytes present"
                ),
            ))
        }
    };
    let order = file.order();
    let bad = |e: std::io::Error| FormatError::byte(path, data_offset, format!("cannot read the data: {e}"));
    macro_rules! as_f64 {
        ($t:ty) => {
            file.into_vec::<$t>().map_err(bad)?.into_iter().map(|v| v as f64).collect::<Vec<f64>>()
        };
    }
    let flat: Vec<f64> = match (ts.type_char(), size) {
        (TypeChar::Float, 4) => as_f64!(f32),
        (TypeChar::Float, _) => as_f64!(f64),
        (TypeChar::Int, 1) => as_f64!(i8),
        (TypeChar::Int, 2) => as_f64!(i16),
        (TypeChar::Int, 4) => as_f64!(i32),
        (TypeChar::Int, _) => as_f64!(i64),
        (TypeChar::Uint, 1) => as_f64!(u8),
        (TypeChar::Uint, 2) => as_f64!(u16),
        (TypeChar::Uint, 4) => as_f64!(u32),
        (TypeChar::Uint, _) => as_f64!(u64),
        _ => file.into_vec::<bool>().map_err(bad)?.into_iter().map(|v| v as u8 as f64).collect(),
    };
    if flat.len() != n {
        return Err(FormatError::byte(path, data_offset, format!("read {} values, the shape needs {n}", flat.len())));
    }
    let data = if order == Order::Fortran && shape.len() > 1 { fortran_to_c(&flat, &shape) } else { flat };
    Ok(Array { shape, data })
}

/// Reorders a column-major (Fortran) array to row-major.
fn fortran_to_c(src: &[f64], shape: &[usize]) -> Vec<f64> {
    let nd = shape.len();
    let mut out = vec![0.0; src.len()];
    let mut idx = vec![0usize; nd];
    for v in out.iter_mut() {
        // Fortran offset of the current C-order index.
        let mut off = 0;
        let mut stride = 1;
        for d in 0..nd {
            off += idx[d] * stride;
            stride *= shape[d];
        }
        *v = src[off];
        for d in (0..nd).rev() {
            idx[d] += 1;
            if idx[d] < shape[d] {
                break;
            }
            idx[d] = 0;
        }
    }
    out
}

/// Reads an N×`cols` array (e.g. GPR's N×6 poses), refusing any other shape.
pub fn read_matrix(path: &Path, bytes: &[u8], cols: usize) -> FormatResult<(usize, Vec<f64>)> {
    let a = read(path, bytes)?;
    match a.shape.as_slice() {
        [n, c] if *c == cols => Ok((*n, a.data)),
        [c] if *c == cols => Ok((1, a.data)),
        s => Err(FormatError::new(path, format!("shape {s:?}, expected N×{cols}"))),
    }
}

/// An NPY v1.0 header (magic, version, length, `dict` padded with spaces and a newline so
/// the data starts at a multiple of 64 bytes), as `numpy.save` writes it.
pub fn header(dict: &str) -> Vec<u8> {
    let mut d = dict.to_string();
    while !(10 + d.len() + 1).is_multiple_of(64) {
        d.push(' ');
    }
    d.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(d.len() as u16).to_le_bytes());
    out.extend_from_slice(d.as_bytes());
    out
}

/// Writes a C-order little-endian f64 (`<f8`) or f32 (`<f4`) array (tests, tools).
pub fn write_f64(shape: &[usize], data: &[f64], f32_values: bool, fortran: bool, big_endian: bool) -> Vec<u8> {
    let descr = format!("{}{}", if big_endian { '>' } else { '<' }, if f32_values { "f4" } else { "f8" });
    let shape_txt = match shape.len() {
        1 => format!("({},)", shape[0]),
        _ => format!("({})", shape.iter().map(|s| s.to_string()).collect::<Vec<_>>().join(", ")),
    };
    let dict = format!(
        "{{'descr': '{descr}', 'fortran_order': {}, 'shape': {shape_txt}, }}",
        if fortran { "True" } else { "False" }
    );
    let mut out = header(&dict);
    let ordered: Vec<f64> = if fortran && shape.len() == 2 {
        let (r, c) = (shape[0], shape[1]);
        (0..c).flat_map(|j| (0..r).map(move |i| (i, j))).map(|(i, j)| data[i * c + j]).collect()
    } else {
        data.to_vec()
    };
    for v in ordered {
        if f32_values {
            let b = (v as f32).to_bits();
            out.extend_from_slice(&if big_endian { b.to_be_bytes() } else { b.to_le_bytes() });
        } else {
            let b = v.to_bits();
            out.extend_from_slice(&if big_endian { b.to_be_bytes() } else { b.to_le_bytes() });
        }
    }
    out
}
