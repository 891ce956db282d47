//! PCD point clouds (Point Cloud Library format v0.5–0.7): `ascii`, `binary` and
//! `binary_compressed`, any field layout (x y z, intensity, padding fields `_`, `count` > 1).
//!
//! Sizes the header declares are checked against the bytes present before anything is
//! allocated: a truncated file, a compressed size past the end of the file, an
//! uncompressed size that is not points × record size, or one the stream cannot reach
//! (LZF expands at most 88×) are errors naming the byte offset.
use super::{lzf, FormatError, FormatResult, PointCloud};
use std::path::Path;

/// Element type of a field.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    F,
    I,
    U,
}

/// One field of the header: name, bytes per element, type, elements per point.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Field {
    pub name: String,
    pub size: usize,
    pub kind: Kind,
    pub count: usize,
}

impl Field {
    fn bytes(&self) -> usize {
        self.size * self.count
    }
}

/// Encoding of the data section.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Encoding {
    Ascii,
    Binary,
    BinaryCompressed,
}

/// A parsed header.
#[derive(Debug, Clone, PartialEq)]
pub struct Header {
    pub fields: Vec<Field>,
    pub width: usize,
    pub height: usize,
    pub points: usize,
    pub encoding: Encoding,
    /// Byte offset where the data section starts.
    pub data_offset: usize,
    /// Line number of the DATA line (1-based).
    pub data_line: usize,
}

impl Header {
    /// Bytes of one point in the binary encodings.
    pub fn record_size(&self) -> usize {
        self.fields.iter().map(Field::bytes).sum()
    }
}

/// Upper bound on the fields of a header (real files have < 20).
const MAX_FIELDS: usize = 1024;
/// Upper bound on `count` of one field.
const MAX_COUNT: usize = 1 << 16;

fn parse_usize(path: &Path, line: usize, key: &str, tok: &str) -> FormatResult<usize> {
    tok.parse::<usize>()
        .map_err(|_| FormatError::line(path, line, format!("{key}: `{tok}` is not a non-negative integer")))
}

/// Parses the header of a PCD file.
pub fn parse_header(path: &Path, bytes: &[u8]) -> FormatResult<Header> {
    let mut pos = 0usize;
    let mut line_no = 0usize;
    let mut names: Option<Vec<String>> = None;
    let mut sizes: Option<Vec<usize>> = None;
    let mut kinds: Option<Vec<Kind>> = None;
    let mut counts: Option<Vec<usize>> = None;
    let (mut width, mut height, mut points) = (None, None, None);
    loop {
        if pos >= bytes.len() {
            return Err(FormatError::byte(path, pos, "end of file before the header's DATA line (not a PCD file?)"));
        }
        let end = bytes[pos..].iter().position(|&b| b == b'\n').map(|e| pos + e).unwrap_or(bytes.len());
        line_no += 1;
        let raw = &bytes[pos..end];
        let start = pos;
        pos = (end + 1).min(bytes.len());
        if raw.len() > 1 << 16 {
            return Err(FormatError::line(path, line_no, "header line longer than 64 KiB (not a PCD file?)"));
        }
        let text = std::str::from_utf8(raw)
            .map_err(|_| FormatError::byte(path, start, "header line is not text (not a PCD file?)"))?
            .trim();
        if text.is_empty() || text.starts_with('#') {
            continue;
        }
        let mut toks = text.split_whitespace();
        let key = toks.next().unwrap_or("").to_ascii_uppercase();
        let rest: Vec<&str> = toks.collect();
        if rest.len() > MAX_FIELDS {
            return Err(FormatError::line(path, line_no, format!("{key} lists more than {MAX_FIELDS} values")));
        }
        match key.as_str() {
            "VERSION" => {}
            "FIELDS" | "COLUMNS" => names = Some(rest.iter().map(|s| s.to_string()).collect()),
            "SIZE" => {
                let v = rest
                    .iter()
                    .map(|t| match parse_usize(path, line_no, "SIZE", t)? {
                        s @ (1 | 2 | 4 | 8) => Ok(s),
                        s => Err(FormatError::line(path, line_no, format!("SIZE {s}: a field has 1, 2, 4 or 8 bytes"))),
                    })
                    .collect::<FormatResult<Vec<_>>>()?;
                sizes = Some(v);
            }
            "TYPE" => {
                let v = rest
                    .iter()
                    .map(|t| match *t {
                        "F" | "f" => Ok(Kind::F),
                        "I" | "i" => Ok(Kind::I),
                        "U" | "u" => Ok(Kind::U),
                        other => Err(FormatError::line(
                            path,
                            line_no,
                            format!("TYPE `{other}` is not a field type (F, I or U)"),
                        )),
                    })
                    .collect::<FormatResult<Vec<_>>>()?;
                kinds = Some(v);
            }
            "COUNT" => {
                let v = rest
                    .iter()
                    .map(|t| match parse_usize(path, line_no, "COUNT", t)? {
                        c if c <= MAX_COUNT => Ok(c),
                        c => Err(FormatError::line(path, line_no, format!("COUNT {c} exceeds {MAX_COUNT}"))),
                    })
                    .collect::<FormatResult<Vec<_>>>()?;
                counts = Some(v);
            }
            "WIDTH" | "HEIGHT" | "POINTS" => {
                let tok =
                    rest.first().ok_or_else(|| FormatError::line(path, line_no, format!("{key} without a value")))?;
                let v = parse_usize(path, line_no, &key, tok)?;
                match key.as_str() {
                    "WIDTH" => width = Some(v),
                    "HEIGHT" => height = Some(v),
                    _ => points = Some(v),
                }
            }
            "VIEWPOINT" => {}
            "DATA" => {
                let enc = match rest.first().map(|s| s.to_ascii_lowercase()).as_deref() {
                    Some("ascii") => Encoding::Ascii,
                    Some("binary") => Encoding::Binary,
                    Some("binary_compressed") => Encoding::BinaryCompressed,
                    Some(other) => {
                        return Err(FormatError::line(
                            path,
                            line_no,
                            format!("DATA `{other}`: expected ascii, binary or binary_compressed"),
                        ))
                    }
                    None => return Err(FormatError::line(path, line_no, "DATA without an encoding")),
                };
                let names = names.ok_or_else(|| FormatError::line(path, line_no, "no FIELDS line before DATA"))?;
                let sizes = sizes.ok_or_else(|| FormatError::line(path, line_no, "no SIZE line before DATA"))?;
                let kinds = kinds.ok_or_else(|| FormatError::line(path, line_no, "no TYPE line before DATA"))?;
                let counts = counts.unwrap_or_else(|| vec![1; names.len()]);
                if sizes.len() != names.len() || kinds.len() != names.len() || counts.len() != names.len() {
                    return Err(FormatError::line(
                        path,
                        line_no,
                        format!(
                            "FIELDS has {} entries but SIZE {}, TYPE {}, COUNT {}",
                            names.len(),
                            sizes.len(),
                            kinds.len(),
                            counts.len()
                        ),
                    ));
                }
                let mut fields = Vec::with_capacity(names.len());
                for (((name, size), kind), count) in names.into_iter().zip(sizes).zip(kinds).zip(counts) {
                    if kind == Kind::F && size != 4 && size != 8 {
                        return Err(FormatError::line(
                            path,
                            line_no,
                            format!("field `{name}`: F fields have 4 or 8 bytes, not {size}"),
                        ));
                    }
                    fields.push(Field { name, size, kind, count });
                }
                for axis in ["x", "y", "z"] {
                    match fields.iter().find(|f| f.name == axis) {
                        None => {
                            return Err(FormatError::line(
                                path,
                                line_no,
                                format!(
                                    "no `{axis}` field (fields: {})",
                                    fields.iter().map(|f| f.name.as_str()).collect::<Vec<_>>().join(" ")
                                ),
                            ))
                        }
                        Some(f) if f.count != 1 => {
                            return Err(FormatError::line(
                                path,
                                line_no,
                                format!("field `{axis}` has COUNT {}, expected 1", f.count),
                            ))
                        }
                        _ => {}
                    }
                }
                let width = width.unwrap_or(0);
                let height = height.unwrap_or(1);
                let points = match points {
                    Some(p) => p,
                    None => width
                        .checked_mul(height)
                        .ok_or_else(|| FormatError::line(path, line_no, "WIDTH × HEIGHT overflows"))?,
                };
                return Ok(Header {
                    fields,
                    width,
                    height,
                    points,
                    encoding: enc,
                    data_offset: pos,
                    data_line: line_no,
                });
            }
            other => {
                return Err(FormatError::line(
                    path,
                    line_no,
                    format!("unknown header keyword `{other}` (not a PCD file?)"),
                ));
            }
        }
    }
}

fn value_at(bytes: &[u8], kind: Kind, size: usize) -> f64 {
    let mut b8 = [0u8; 8];
    b8[..size].copy_from_slice(&bytes[..size]);
    match (kind, size) {
        (Kind::F, 4) => f32::from_le_bytes([b8[0], b8[1], b8[2], b8[3]]) as f64,
        (Kind::F, _) => f64::from_le_bytes(b8),
        (Kind::U, _) => u64::from_le_bytes(b8) as f64,
        (Kind::I, _) => {
            let shift = 64 - 8 * size as u32;
            ((i64::from_le_bytes(b8) << shift) >> shift) as f64
        }
    }
}

/// Column of x, y, z and intensity in the field list, and their byte offsets in a record.
struct Layout {
    xyz: [usize; 3],
    intensity: Option<usize>,
    offsets: Vec<usize>,
}

fn layout(h: &Header) -> Layout {
    let find = |n: &str| h.fields.iter().position(|f| f.name == n);
    let mut offsets = Vec::with_capacity(h.fields.len());
    let mut o = 0;
    for f in &h.fields {
        offsets.push(o);
        o += f.bytes();
    }
    let intensity =
        find("intensity").or_else(|| find("i")).or_else(|| find("reflectance")).filter(|&i| h.fields[i].count == 1);
    Layout { xyz: [find("x").unwrap_or(0), find("y").unwrap_or(0), find("z").unwrap_or(0)], intensity, offsets }
}

/// Reads a PCD file from its bytes.
pub fn read(path: &Path, bytes: &[u8]) -> FormatResult<PointCloud> {
    let h = parse_header(path, bytes)?;
    let lay = layout(&h);
    let data = &bytes[h.data_offset.min(bytes.len())..];
    let rec = h.record_size();
    let mut cloud = PointCloud { points: Vec::new(), intensity: lay.intensity.map(|_| Vec::new()) };
    match h.encoding {
        Encoding::Ascii => read_ascii(path, &h, &lay, data, &mut cloud)?,
        Encoding::Binary => {
            let need = h.points.checked_mul(rec).filter(|&n| n <= data.len()).ok_or_else(|| {
                FormatError::byte(
                    path,
                    bytes.len(),
                    format!(
                        "truncated: the header declares {} points of {rec} bytes ({} bytes) but the data section holds {} bytes",
                        h.points,
                        h.points as u128 * rec as u128,
                        data.len()
                    ),
                )
            })?;
            let _ = need;
            cloud.points.reserve(h.points);
            for p in 0..h.points {
                let r = &data[p * rec..(p + 1) * rec];
                push_point(&h, &lay, &mut cloud, |f| &r[lay.offsets[f]..]);
            }
        }
        Encoding::BinaryCompressed => {
            let off = h.data_offset;
            if data.len() < 8 {
                return Err(FormatError::byte(
                    path,
                    bytes.len(),
                    "truncated: binary_compressed data needs its two 4-byte sizes",
                ));
            }
            let csize = u32::from_le_bytes([data[0], data[1], data[2], data[3]]) as usize;
            let usize_ = u32::from_le_bytes([data[4], data[5], data[6], data[7]]) as usize;
            let stream = &data[8..];
            if csize > stream.len() {
                return Err(FormatError::byte(
                    path,
                    off,
                    format!("truncated: compressed size {csize} bytes, only {} bytes follow", stream.len()),
                ));
            }
            let expected = h
                .points
                .checked_mul(rec)
                .ok_or_else(|| FormatError::byte(path, off, "points × record size overflows"))?;
            if usize_ != expected {
                return Err(FormatError::byte(
                    path,
                    off + 4,
                    format!("uncompressed size {usize_} bytes, but {} points of {rec} bytes need {expected}", h.points),
                ));
            }
            if expected > csize.saturating_mul(88) + 64 {
                return Err(FormatError::byte(
                    path,
                    off + 4,
                    format!("uncompressed size {expected} bytes cannot come from {csize} compressed bytes (LZF expands at most 88×)"),
                ));
            }
            let cols = if expected == 0 {
                Vec::new()
            } else {
                lzf::decompress(&stream[..csize], expected).map_err(|e| {
                    FormatError::byte(
                        path,
                        off + 8 + e.offset,
                        format!("LZF stream does not decompress: {}", e.message),
                    )
                })?
            };
            // Column-major (structure of arrays): field f's values of all points are contiguous.
            let mut col_start = Vec::with_capacity(h.fields.len());
            let mut o = 0;
            for f in &h.fields {
                col_start.push(o);
                o += f.bytes() * h.points;
            }
            cloud.points.reserve(h.points);
            for p in 0..h.points {
                push_point(&h, &lay, &mut cloud, |f| &cols[col_start[f] + p * h.fields[f].bytes()..]);
            }
        }
    }
    Ok(cloud)
}

fn push_point<'a>(h: &Header, lay: &Layout, cloud: &mut PointCloud, at: impl Fn(usize) -> &'a [u8]) {
    let v = |f: usize| value_at(at(f), h.fields[f].kind, h.fields[f].size) as f32;
    cloud.points.push([v(lay.xyz[0]), v(lay.xyz[1]), v(lay.xyz[2])]);
    if let (Some(i), Some(int)) = (lay.intensity, cloud.intensity.as_mut()) {
        int.push(v(i));
    }
}

fn read_ascii(path: &Path, h: &Header, lay: &Layout, data: &[u8], cloud: &mut PointCloud) -> FormatResult<()> {
    let text = std::str::from_utf8(data)
        .map_err(|e| FormatError::byte(path, h.data_offset + e.valid_up_to(), "ascii data is not text"))?;
    let per_point: usize = h.fields.iter().map(|f| f.count).sum();
    // Column index of each field's first value in a line.
    let mut first = Vec::with_capacity(h.fields.len());
    let mut c = 0;
    for f in &h.fields {
        first.push(c);
        c += f.count;
    }
    cloud.points.reserve(h.points.min(data.len() / 2 + 1));
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
    let mut toks: Vec<&str> = Vec::with_capacity(per_point);
    for p in 0..h.points {
        let Some((i, l)) = lines.next() else {
            return Err(FormatError::line(
                path,
                h.data_line + text.lines().count() + 1,
                format!("truncated: the header declares {} points, the file has {p}", h.points),
            ));
        };
        let line_no = h.data_line + 1 + i;
        toks.clear();
        toks.extend(l.split_whitespace());
        if toks.len() != per_point {
            return Err(FormatError::line(
                path,
                line_no,
                format!("{} values, the fields need {per_point}", toks.len()),
            ));
        }
        let num = |f: usize| -> FormatResult<f32> {
            let t = toks[first[f]];
            t.parse::<f64>().map(|v| v as f32).map_err(|_| {
                FormatError::line(path, line_no, format!("field `{}`: `{t}` is not a number", h.fields[f].name))
            })
        };
        cloud.points.push([num(lay.xyz[0])?, num(lay.xyz[1])?, num(lay.xyz[2])?]);
        if let (Some(i), Some(int)) = (lay.intensity, cloud.intensity.as_mut()) {
            int.push(num(i)?);
        }
    }
    Ok(())
}

/// Writes a cloud as PCD v0.7 with fields x y z (and intensity when present), F 4 bytes.
pub fn write(cloud: &PointCloud, encoding: Encoding) -> Vec<u8> {
    let n = cloud.points.len();
    let with_i = cloud.intensity.as_ref().filter(|i| i.len() == n);
    let nf = if with_i.is_some() { 4 } else { 3 };
    let mut out = String::new();
    out.push_str("# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\n");
    out.push_str(if with_i.is_some() { "FIELDS x y z intensity\n" } else { "FIELDS x y z\n" });
    out.push_str(&format!("SIZE{}\nTYPE{}\nCOUNT{}\n", " 4".repeat(nf), " F".repeat(nf), " 1".repeat(nf)));
    out.push_str(&format!("WIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\n"));
    let value = |p: usize, f: usize| if f < 3 { cloud.points[p][f] } else { with_i.map(|i| i[p]).unwrap_or(0.0) };
    match encoding {
        Encoding::Ascii => {
            out.push_str("DATA ascii\n");
            for p in 0..n {
                let line: Vec<String> = (0..nf).map(|f| format!("{:?}", value(p, f))).collect();
                out.push_str(&line.join(" "));
                out.push('\n');
            }
            out.into_bytes()
        }
        Encoding::Binary => {
            out.push_str("DATA binary\n");
            let mut b = out.into_bytes();
            for p in 0..n {
                for f in 0..nf {
                    b.extend_from_slice(&value(p, f).to_le_bytes());
                }
            }
            b
        }
        Encoding::BinaryCompressed => {
            out.push_str("DATA binary_compressed\n");
            let mut cols = Vec::with_capacity(n * nf * 4);
            for f in 0..nf {
                for p in 0..n {
                    cols.extend_from_slice(&value(p, f).to_le_bytes());
                }
            }
            let c = lzf::compress(&cols);
            let mut b = out.into_bytes();
            b.extend_from_slice(&(c.len() as u32).to_le_bytes());
            b.extend_from_slice(&(cols.len() as u32).to_le_bytes());
            b.extend_from_slice(&c);
            b
        }
    }
}
