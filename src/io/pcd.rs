//! PCL's PCD format: reader and writer for `ascii`, `binary` and `binary_compressed` (LZF) bodies.
//!
//! The parser is our own (header → precomputed field layout → decode straight from the byte
//! slice), so a 1M-point binary body decodes at memory speed and every failure is a typed
//! [`Error`] naming the file. What maps where when reading:
//!
//! | PCD field | `PointCloud` |
//! | --- | --- |
//! | `x y z` (COUNT 1) | `positions`, `position_kind` = F32 or F64 |
//! | `rgb` (U4, or F4 float-packed) | `colors` (bytes r = bits 16–23, g = 8–15, b = 0–7); the top byte of an `rgb` field is not colour and is ignored |
//! | `rgba` (U4 or F4) | `colors`, plus an extra U8 field `alpha` when some alpha byte is not 255 |
//! | `normal_x normal_y normal_z` | `normals` |
//! | `curvature` | `curvature` |
//! | `label`, `instance` (integer, fits i32) | `labels`, `instances` |
//! | `_` | padding, skipped |
//! | anything else | `fields`, with its [`ScalarKind`]; a COUNT n field `f` becomes `f_0 … f_{n-1}` |
//!
//! The writer reverses the table: positions as F4 (F8 when `position_kind` is F64 or an
//! integer kind), colours packed into `rgb` F4 with alpha byte 255 as PCL's `PointXYZRGB` does
//! (`rgba` U4 when an `alpha` field is present; in ascii bodies `rgb` is written as TYPE U,
//! because a float-packed opaque colour is a NaN and would print as `nan`), normals and
//! curvature as F4 unless a value is not exactly an f32 (then F8), labels and instances as U4
//! (I4 if one is negative), extra fields with their own kind, and consecutive extra fields
//! `f_0 … f_{n-1}` of one kind as a single COUNT n field `f`.
//!
//! Organised clouds (`HEIGHT > 1`) follow [`NanPolicy`]: `Keep` keeps every pixel and sets
//! `organization`; `Auto` and `Drop` drop non-finite points and record each kept point's row
//! `v·width + u` in `source_index` (it stays `None` when nothing was dropped, and then an
//! organised cloud keeps its `organization`); `Error` (and `Auto` on an unorganised cloud) fails with
//! [`Error::NonFinite`]. The `VIEWPOINT` translation goes to `PointCloud::viewpoint`; its
//! orientation quaternion has no home in `PointCloud`, so it is available from
//! [`read_header`] and can be written back with [`write_cloud_with`].
//!
//! In ascii bodies a float-packed `rgb`/`rgba` token made only of digits is read as the decimal
//! of its 32 bits (what PCL writes); any other token is parsed as a float and its bits used.
//!
//! Sizes declared by the header are never trusted for allocation: the body length is checked
//! first (a file declaring 2·10⁹ points with a short body fails at once). A body shorter than
//! `POINTS` records is [`Error::Truncated`]; one holding whole records (or ascii rows) beyond
//! `POINTS` is [`Error::Malformed`], since they would be silently lost.

use crate::cloud::{Organization, PointCloud, ScalarField, ScalarKind, color_from_u8, color_to_u8};
use crate::error::{Error, Result};
use crate::io::{NanPolicy, ReadOptions};
use rayon::prelude::*;
use std::io::Write;
use std::path::Path;

const FORMAT: &str = "PCD";

/// How a PCD file stores its body.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PcdEncoding {
    /// Text, one point per line.
    Ascii,
    /// Packed little-endian records.
    #[default]
    Binary,
    /// Column-major records compressed with LZF.
    BinaryCompressed,
}

/// One `FIELDS` entry of a PCD header with its storage and its byte offset in a record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PcdField {
    /// Field name (`x`, `rgb`, `_` for padding, …).
    pub name: String,
    /// Bytes per element (`SIZE`).
    pub size: usize,
    /// Type letter (`TYPE`): `I`, `U` or `F`.
    pub type_char: char,
    /// Elements per point (`COUNT`).
    pub count: usize,
    /// Storage kind; `None` only for `_` padding, whose type is irrelevant.
    pub kind: Option<ScalarKind>,
    /// Byte offset of the field inside a row-major record.
    pub offset: usize,
}

impl PcdField {
    /// Bytes the field occupies per point (`SIZE · COUNT`).
    pub fn bytes(&self) -> usize {
        self.size * self.count
    }

    /// True for PCL's `_` padding fields, which carry no data.
    pub fn is_padding(&self) -> bool {
        self.name == "_"
    }
}

/// A parsed PCD header: everything before the body, with the record layout precomputed.
#[derive(Debug, Clone, PartialEq)]
pub struct PcdHeader {
    /// `VERSION` as written (`0.7`, `.7`, `.5`), if present.
    pub version: Option<String>,
    /// The fields in file order.
    pub fields: Vec<PcdField>,
    /// `WIDTH`.
    pub width: usize,
    /// `HEIGHT` (1 for unorganised clouds).
    pub height: usize,
    /// `VIEWPOINT` translation (tx ty tz), if the line is present.
    pub viewpoint_translation: Option<[f64; 3]>,
    /// `VIEWPOINT` orientation quaternion (qw qx qy qz); identity when the line is absent.
    pub viewpoint_orientation: [f64; 4],
    /// `POINTS`.
    pub points: usize,
    /// `DATA`.
    pub encoding: PcdEncoding,
    /// Bytes per row-major record (sum of `SIZE · COUNT`, padding included).
    pub record_size: usize,
    /// Byte offset of the body in the file.
    pub data_offset: usize,
}

fn malformed(path: &Path, detail: impl Into<String>) -> Error {
    Error::Malformed {
        path: path.to_path_buf(),
        format: FORMAT,
        detail: detail.into(),
    }
}

fn truncated(path: &Path, detail: impl Into<String>) -> Error {
    Error::Truncated {
        path: path.to_path_buf(),
        format: FORMAT,
        detail: detail.into(),
    }
}

fn unsupported(path: &Path, detail: impl Into<String>) -> Error {
    Error::Unsupported {
        path: path.to_path_buf(),
        format: FORMAT,
        detail: detail.into(),
    }
}

fn kind_of(type_char: char, size: usize) -> Option<ScalarKind> {
    Some(match (type_char, size) {
        ('I', 1) => ScalarKind::I8,
        ('I', 2) => ScalarKind::I16,
        ('I', 4) => ScalarKind::I32,
        ('U', 1) => ScalarKind::U8,
        ('U', 2) => ScalarKind::U16,
        ('U', 4) => ScalarKind::U32,
        ('F', 4) => ScalarKind::F32,
        ('F', 8) => ScalarKind::F64,
        _ => return None,
    })
}

fn type_and_size(kind: ScalarKind) -> (char, usize) {
    match kind {
        ScalarKind::I8 => ('I', 1),
        ScalarKind::U8 => ('U', 1),
        ScalarKind::I16 => ('I', 2),
        ScalarKind::U16 => ('U', 2),
        ScalarKind::I32 => ('I', 4),
        ScalarKind::U32 => ('U', 4),
        ScalarKind::F32 => ('F', 4),
        ScalarKind::F64 => ('F', 8),
    }
}

fn parse_usize(path: &Path, line: usize, key: &str, tok: &str) -> Result<usize> {
    tok.parse::<usize>().map_err(|_| {
        malformed(
            path,
            format!("header line {line}: {key} value `{tok}` is not a non-negative integer"),
        )
    })
}

/// Parses the header of a PCD file (everything up to and including the `DATA` line).
///
/// Lenient where PCL is: `#` comments, a missing `VERSION` or `VIEWPOINT`, `COLUMNS` for
/// `FIELDS`, lower-case keys, extra whitespace, CRLF line ends, missing `COUNT` (all 1),
/// missing `HEIGHT` (1), missing `WIDTH` (= `POINTS`) or `POINTS` (= `WIDTH·HEIGHT`).
/// Strict where data would be lost: list lengths must agree, `POINTS` must equal
/// `WIDTH·HEIGHT`, types must be I/U/F with sizes 1/2/4 (8 for F).
pub fn read_header(path: &Path, bytes: &[u8]) -> Result<PcdHeader> {
    let mut pos = 0usize;
    let mut line_no = 0usize;
    let mut version = None;
    let mut names: Option<Vec<String>> = None;
    let mut sizes: Option<Vec<usize>> = None;
    let mut types: Option<Vec<char>> = None;
    let mut counts: Option<Vec<usize>> = None;
    let mut width: Option<usize> = None;
    let mut height: Option<usize> = None;
    let mut points: Option<usize> = None;
    let mut viewpoint: Option<[f64; 7]> = None;
    let mut encoding = None;
    while pos < bytes.len() {
        line_no += 1;
        let rest = bytes.get(pos..).unwrap_or_default();
        let (raw, next) = match rest.iter().position(|&b| b == b'\n') {
            Some(i) => (rest.get(..i).unwrap_or_default(), pos + i + 1),
            None => (rest, bytes.len()),
        };
        pos = next;
        let line = std::str::from_utf8(raw)
            .map_err(|_| malformed(path, format!("header line {line_no} is not text")))?
            .trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut toks = line.split_ascii_whitespace();
        let key = toks.next().unwrap_or_default().to_ascii_uppercase();
        let vals: Vec<&str> = toks.collect();
        let single = |vals: &[&str]| -> Result<usize> {
            match vals {
                [v] => parse_usize(path, line_no, &key, v),
                _ => Err(malformed(
                    path,
                    format!(
                        "header line {line_no}: {key} needs one value, found {}",
                        vals.len()
                    ),
                )),
            }
        };
        match key.as_str() {
            "VERSION" => version = vals.first().map(|s| s.to_string()),
            "FIELDS" | "COLUMNS" => names = Some(vals.iter().map(|s| s.to_string()).collect()),
            "SIZE" => {
                sizes = Some(
                    vals.iter()
                        .map(|v| parse_usize(path, line_no, "SIZE", v))
                        .collect::<Result<_>>()?,
                )
            }
            "COUNT" => {
                counts = Some(
                    vals.iter()
                        .map(|v| parse_usize(path, line_no, "COUNT", v))
                        .collect::<Result<_>>()?,
                )
            }
            "TYPE" => {
                types = Some(
                    vals.iter()
                        .map(|v| {
                            let mut c = v.chars();
                            match (c.next(), c.next()) {
                                (Some(t), None) => Ok(t.to_ascii_uppercase()),
                                _ => Err(malformed(
                                    path,
                                    format!("header line {line_no}: TYPE `{v}` is not one letter"),
                                )),
                            }
                        })
                        .collect::<Result<_>>()?,
                )
            }
            "WIDTH" => width = Some(single(&vals)?),
            "HEIGHT" => height = Some(single(&vals)?),
            "POINTS" => points = Some(single(&vals)?),
            "VIEWPOINT" => {
                let v: Vec<f64> = vals
                    .iter()
                    .map(|t| t.parse::<f64>())
                    .collect::<std::result::Result<_, _>>()
                    .map_err(|_| {
                        malformed(
                            path,
                            format!("header line {line_no}: VIEWPOINT is not numeric"),
                        )
                    })?;
                let arr: [f64; 7] = v.try_into().map_err(|v: Vec<f64>| {
                    malformed(
                        path,
                        format!(
                            "header line {line_no}: VIEWPOINT needs 7 numbers, found {}",
                            v.len()
                        ),
                    )
                })?;
                viewpoint = Some(arr);
            }
            "DATA" => {
                let kind = vals
                    .first()
                    .map(|s| s.to_ascii_lowercase())
                    .unwrap_or_default();
                encoding = Some(match kind.as_str() {
                    "ascii" => PcdEncoding::Ascii,
                    "binary" => PcdEncoding::Binary,
                    "binary_compressed" => PcdEncoding::BinaryCompressed,
                    other => {
                        return Err(unsupported(
                            path,
                            format!("header line {line_no}: DATA `{other}`"),
                        ));
                    }
                });
                break;
            }
            // Unknown keys carry no point data; PCL skips them too.
            _ => {}
        }
    }
    let encoding = encoding.ok_or_else(|| malformed(path, "no DATA line in the header"))?;
    let names = names.ok_or_else(|| malformed(path, "no FIELDS line in the header"))?;
    if names.is_empty() {
        return Err(malformed(path, "FIELDS lists no field"));
    }
    let nf = names.len();
    let sizes = sizes.ok_or_else(|| malformed(path, "no SIZE line in the header"))?;
    let types = types.ok_or_else(|| malformed(path, "no TYPE line in the header"))?;
    let counts = counts.unwrap_or_else(|| vec![1; nf]);
    for (key, len) in [
        ("SIZE", sizes.len()),
        ("TYPE", types.len()),
        ("COUNT", counts.len()),
    ] {
        if len != nf {
            return Err(malformed(
                path,
                format!("{key} has {len} entries for {nf} FIELDS"),
            ));
        }
    }
    let mut fields = Vec::with_capacity(nf);
    let mut offset = 0usize;
    for (((name, &size), &type_char), &count) in names.iter().zip(&sizes).zip(&types).zip(&counts) {
        if count == 0 {
            return Err(malformed(path, format!("field `{name}` has COUNT 0")));
        }
        let kind = kind_of(type_char, size);
        let padding = name == "_";
        if !padding {
            if kind.is_none() {
                return Err(if matches!((type_char, size), ('I' | 'U', 8)) {
                    unsupported(
                        path,
                        format!("field `{name}` is a 64-bit integer ({type_char}8)"),
                    )
                } else {
                    malformed(
                        path,
                        format!("field `{name}` has TYPE {type_char} SIZE {size}"),
                    )
                });
            }
            if fields.iter().any(|f: &PcdField| f.name == *name) {
                return Err(malformed(
                    path,
                    format!("field `{name}` appears twice in FIELDS"),
                ));
            }
        } else if size == 0 {
            return Err(malformed(path, "padding field `_` has SIZE 0"));
        }
        let field = PcdField {
            name: name.clone(),
            size,
            type_char,
            count,
            kind,
            offset,
        };
        offset = size
            .checked_mul(count)
            .and_then(|b| offset.checked_add(b))
            .ok_or_else(|| malformed(path, "record size overflows"))?;
        fields.push(field);
    }
    let height_v = height.unwrap_or(1);
    let (width, points) = match (width, points) {
        (Some(w), Some(p)) => (w, p),
        (Some(w), None) => (
            w,
            w.checked_mul(height_v)
                .ok_or_else(|| malformed(path, "WIDTH × HEIGHT overflows"))?,
        ),
        (None, Some(p)) if height_v <= 1 => (p, p),
        (None, Some(_)) => return Err(malformed(path, "HEIGHT given without WIDTH")),
        (None, None) => return Err(malformed(path, "neither WIDTH nor POINTS in the header")),
    };
    if width.checked_mul(height_v) != Some(points) {
        return Err(malformed(
            path,
            format!("POINTS {points} but WIDTH × HEIGHT = {width} × {height_v}"),
        ));
    }
    let (viewpoint_translation, viewpoint_orientation) = match viewpoint {
        Some(v) => (Some([v[0], v[1], v[2]]), [v[3], v[4], v[5], v[6]]),
        None => (None, [1.0, 0.0, 0.0, 0.0]),
    };
    Ok(PcdHeader {
        version,
        fields,
        width,
        height: height_v,
        viewpoint_translation,
        viewpoint_orientation,
        points,
        encoding,
        record_size: offset,
        data_offset: pos,
    })
}

/// The decoded body: either row-major records or PCL's column-major decompressed blocks.
struct Body<'a> {
    data: &'a [u8],
    n: usize,
    /// Column-major (binary_compressed): field f's block starts at `n · block_offset[f]`.
    column_major: bool,
    record: usize,
    /// Per field, the offset used for its block in column-major data (padding may be absent).
    block_offset: Vec<usize>,
}

impl Body<'_> {
    /// The bytes from element `elem` of field `f` of point 0 to that of point n−1, and the stride.
    fn column(&self, fi: usize, f: &PcdField, elem: usize) -> (&[u8], usize) {
        let (base, stride) = if self.column_major {
            let off = self.block_offset.get(fi).copied().unwrap_or(0);
            (self.n * off + elem * f.size, f.bytes())
        } else {
            (f.offset + elem * f.size, self.record)
        };
        let end = base + (self.n - 1) * stride + f.size;
        (self.data.get(base..end).unwrap_or_default(), stride)
    }
}

macro_rules! each_value {
    ($slice:expr, $stride:expr, $t:ty, $sink:expr) => {{
        const W: usize = std::mem::size_of::<$t>();
        for (i, c) in $slice.chunks($stride).enumerate() {
            if let Some(a) = c.first_chunk::<W>() {
                $sink(i, <$t>::from_le_bytes(*a) as f64);
            }
        }
    }};
}

/// Calls `sink(point, value)` for element `elem` of field `fi`, with the kind matched once.
fn for_each_value(
    body: &Body,
    fi: usize,
    f: &PcdField,
    elem: usize,
    mut sink: impl FnMut(usize, f64),
) {
    let (s, stride) = body.column(fi, f, elem);
    match f.kind {
        Some(ScalarKind::F32) => each_value!(s, stride, f32, sink),
        Some(ScalarKind::F64) => each_value!(s, stride, f64, sink),
        Some(ScalarKind::I8) => each_value!(s, stride, i8, sink),
        Some(ScalarKind::U8) => each_value!(s, stride, u8, sink),
        Some(ScalarKind::I16) => each_value!(s, stride, i16, sink),
        Some(ScalarKind::U16) => each_value!(s, stride, u16, sink),
        Some(ScalarKind::I32) => each_value!(s, stride, i32, sink),
        Some(ScalarKind::U32) => each_value!(s, stride, u32, sink),
        None => {}
    }
}

/// Decodes three COUNT-1 fields into `[f64; 3]` rows, in one pass over row-major f32 records
/// (the common case) or one pass per axis otherwise.
fn vec3_column(body: &Body, fields: &[PcdField], idx: [usize; 3]) -> Vec<[f64; 3]> {
    let mut out = vec![[0.0f64; 3]; body.n];
    let all_f32 = idx.iter().all(|&fi| {
        fields
            .get(fi)
            .is_some_and(|f| f.kind == Some(ScalarKind::F32))
    });
    if all_f32 && !body.column_major {
        let offs = idx.map(|fi| fields.get(fi).map_or(0, |f| f.offset));
        let get = |rec: &[u8], o: usize| {
            rec.get(o..)
                .and_then(|s| s.first_chunk::<4>())
                .map_or(0.0, |a| f64::from(f32::from_le_bytes(*a)))
        };
        // Blocks of 64k points in parallel: first-touch of the output pages dominates.
        const BLOCK: usize = 1 << 16;
        out.par_chunks_mut(BLOCK)
            .zip(body.data.par_chunks(BLOCK * body.record))
            .for_each(|(o, d)| {
                for (p, rec) in o.iter_mut().zip(d.chunks(body.record)) {
                    *p = [get(rec, offs[0]), get(rec, offs[1]), get(rec, offs[2])];
                }
            });
        return out;
    }
    for (a, &fi) in idx.iter().enumerate() {
        if let Some(f) = fields.get(fi) {
            for_each_value(body, fi, f, 0, |i, v| {
                if let Some(p) = out.get_mut(i) {
                    p[a] = v;
                }
            });
        }
    }
    out
}

fn column_f64(body: &Body, fi: usize, f: &PcdField, elem: usize) -> Vec<f64> {
    let mut out = vec![0.0; body.n];
    for_each_value(body, fi, f, elem, |i, v| {
        if let Some(o) = out.get_mut(i) {
            *o = v;
        }
    });
    out
}

/// The raw 32 bits of a 4-byte field (packed colours), whatever its TYPE letter.
fn column_bits(body: &Body, fi: usize, f: &PcdField) -> Vec<u32> {
    let (s, stride) = body.column(fi, f, 0);
    s.chunks(stride)
        .map(|c| c.first_chunk::<4>().map_or(0, |a| u32::from_le_bytes(*a)))
        .collect()
}

/// Parses a PCD file already read into memory.
pub fn read_cloud(path: &Path, bytes: &[u8], opts: &ReadOptions) -> Result<PointCloud> {
    let header = read_header(path, bytes)?;
    let n = header.points;
    if n == 0 {
        return Err(Error::Empty {
            path: path.to_path_buf(),
            detail: "the PCD header declares POINTS 0".into(),
        });
    }
    for name in ["x", "y", "z"] {
        if find(&header, name).is_none() {
            return Err(unsupported(
                path,
                format!("no `{name}` field (FIELDS: {})", field_list(&header)),
            ));
        }
    }
    let body_bytes = bytes.get(header.data_offset..).unwrap_or_default();
    let need = n
        .checked_mul(header.record_size)
        .ok_or_else(|| malformed(path, format!("POINTS {n} × record size overflows")))?;
    let decoded: Vec<u8>;
    let mut column_major = false;
    let mut block_offset: Vec<usize> = header.fields.iter().map(|f| f.offset).collect();
    let data: &[u8] = match header.encoding {
        PcdEncoding::Binary => {
            if body_bytes.len() < need {
                return Err(truncated(
                    path,
                    format!(
                        "binary body holds {} bytes, but POINTS {n} × {} bytes per point needs {need} (point {} is the first incomplete one)",
                        body_bytes.len(),
                        header.record_size,
                        body_bytes.len() / header.record_size.max(1)
                    ),
                ));
            }
            let extra = body_bytes.len() - need;
            if extra >= header.record_size.max(1) {
                return Err(malformed(
                    path,
                    format!(
                        "binary body holds {} bytes, {} more records than POINTS {n} declares",
                        body_bytes.len(),
                        extra / header.record_size.max(1)
                    ),
                ));
            }
            body_bytes
        }
        PcdEncoding::BinaryCompressed => {
            column_major = true;
            let (c, u) = match (body_bytes.get(0..4), body_bytes.get(4..8)) {
                (Some(c), Some(u)) => (
                    u32::from_le_bytes([c[0], c[1], c[2], c[3]]) as usize,
                    u32::from_le_bytes([u[0], u[1], u[2], u[3]]) as usize,
                ),
                _ => {
                    return Err(truncated(
                        path,
                        format!(
                            "binary_compressed body holds {} bytes, fewer than its 8-byte size prefix",
                            body_bytes.len()
                        ),
                    ));
                }
            };
            // PCL may leave `_` padding out of the compressed blocks; accept either layout.
            let unpadded: usize = header
                .fields
                .iter()
                .filter(|f| !f.is_padding())
                .map(PcdField::bytes)
                .sum::<usize>()
                .saturating_mul(n);
            if u != need && u != unpadded {
                return Err(malformed(
                    path,
                    format!(
                        "binary_compressed body declares {u} uncompressed bytes, but POINTS {n} × {} bytes per point is {need}",
                        header.record_size
                    ),
                ));
            }
            let payload = body_bytes.get(8..).unwrap_or_default();
            let compressed = payload.get(..c).ok_or_else(|| {
                truncated(
                    path,
                    format!(
                        "binary_compressed body declares {c} compressed bytes, only {} present",
                        payload.len()
                    ),
                )
            })?;
            if u > c.saturating_mul(lzf::MAX_RATIO) {
                return Err(malformed(
                    path,
                    format!("{c} LZF bytes cannot expand to the declared {u} bytes"),
                ));
            }
            decoded = lzf::decompress(compressed, u)
                .map_err(|e| malformed(path, format!("binary_compressed body is corrupt: {e}")))?;
            if u != need {
                let mut off = 0;
                for (b, f) in block_offset.iter_mut().zip(&header.fields) {
                    *b = off;
                    if !f.is_padding() {
                        off += f.bytes();
                    }
                }
            }
            &decoded
        }
        PcdEncoding::Ascii => {
            decoded = ascii_records(path, bytes, &header)?;
            &decoded
        }
    };
    let body = Body {
        data,
        n,
        column_major,
        record: header.record_size,
        block_offset,
    };
    let mut cloud = build_cloud(path, &header, &body)?;
    apply_nan_policy(path, &header, &mut cloud, opts.nan)?;
    Ok(cloud)
}

/// Finds a non-padding field by name.
fn find(header: &PcdHeader, name: &str) -> Option<usize> {
    header.fields.iter().position(|f| f.name == name)
}

fn is_float(f: &PcdField) -> bool {
    matches!(f.kind, Some(ScalarKind::F32 | ScalarKind::F64))
}

fn build_cloud(path: &Path, header: &PcdHeader, body: &Body) -> Result<PointCloud> {
    let fields = &header.fields;
    let mut used = vec![false; fields.len()];
    for (u, f) in used.iter_mut().zip(fields) {
        *u = f.is_padding();
    }
    let mut cloud = PointCloud::default();

    // Positions.
    let mut xyz = [0usize; 3];
    for (a, name) in ["x", "y", "z"].iter().enumerate() {
        let fi = find(header, name).ok_or_else(|| {
            unsupported(
                path,
                format!("no `{name}` field (FIELDS: {})", field_list(header)),
            )
        })?;
        if fields[fi].count != 1 {
            return Err(unsupported(
                path,
                format!("field `{name}` has COUNT {}", fields[fi].count),
            ));
        }
        xyz[a] = fi;
        used[fi] = true;
    }
    cloud.positions = vec3_column(body, fields, xyz);
    let kinds: Vec<_> = xyz.iter().map(|&fi| fields[fi].kind).collect();
    cloud.position_kind = if kinds.iter().all(|k| *k == kinds[0]) {
        kinds[0]
    } else {
        Some(ScalarKind::F64)
    };

    // Colours.
    let color_field = ["rgb", "rgba"]
        .iter()
        .filter_map(|name| find(header, name))
        .find(|&fi| fields[fi].size == 4 && fields[fi].count == 1);
    let mut alpha_field = None;
    if let Some(fi) = color_field {
        used[fi] = true;
        let bits = column_bits(body, fi, &fields[fi]);
        let colors = bits
            .par_iter()
            .map(|&v| {
                [
                    color_from_u8((v >> 16) as u8),
                    color_from_u8((v >> 8) as u8),
                    color_from_u8(v as u8),
                ]
            })
            .collect();
        cloud.colors = Some(colors);
        if fields[fi].name == "rgba" && bits.iter().any(|&v| v >> 24 != 255) {
            alpha_field = Some(ScalarField {
                name: "alpha".into(),
                kind: ScalarKind::U8,
                values: bits.iter().map(|&v| f64::from(v >> 24)).collect(),
            });
        }
    }

    // Normals.
    let nrm: Vec<usize> = ["normal_x", "normal_y", "normal_z"]
        .iter()
        .filter_map(|name| find(header, name))
        .filter(|&fi| fields[fi].count == 1 && is_float(&fields[fi]))
        .collect();
    if let [a, b, c] = nrm[..] {
        used[a] = true;
        used[b] = true;
        used[c] = true;
        cloud.normals = Some(vec3_column(body, fields, [a, b, c]));
    }

    // Curvature.
    if let Some(fi) =
        find(header, "curvature").filter(|&fi| fields[fi].count == 1 && is_float(&fields[fi]))
    {
        used[fi] = true;
        cloud.curvature = Some(column_f64(body, fi, &fields[fi], 0));
    }

    // Labels and instances (integers that fit i32; otherwise they stay extra fields).
    for name in ["label", "instance"] {
        let Some(fi) = find(header, name) else {
            continue;
        };
        let f = &fields[fi];
        if f.count != 1 || is_float(f) {
            continue;
        }
        let v = column_f64(body, fi, f, 0);
        if v.iter()
            .all(|&x| x >= f64::from(i32::MIN) && x <= f64::from(i32::MAX))
        {
            used[fi] = true;
            let ints = v.into_iter().map(|x| x as i32).collect();
            if name == "label" {
                cloud.labels = Some(ints);
            } else {
                cloud.instances = Some(ints);
            }
        }
    }

    // Everything else, by name (COUNT n → name_0 … name_{n-1}).
    for (fi, f) in fields.iter().enumerate() {
        if used[fi] {
            continue;
        }
        let Some(kind) = f.kind else { continue };
        for e in 0..f.count {
            let name = if f.count == 1 {
                f.name.clone()
            } else {
                format!("{}_{e}", f.name)
            };
            cloud.fields.push(ScalarField {
                name,
                kind,
                values: column_f64(body, fi, f, e),
            });
        }
    }
    if let Some(mut a) = alpha_field {
        if cloud.field("alpha").is_some() {
            a.name = "rgba_alpha".into();
        }
        cloud.fields.push(a);
    }
    cloud.viewpoint = header.viewpoint_translation;
    Ok(cloud)
}

fn field_list(header: &PcdHeader) -> String {
    header
        .fields
        .iter()
        .map(|f| f.name.as_str())
        .collect::<Vec<_>>()
        .join(" ")
}

fn compact<T: Copy>(v: &mut Vec<T>, keep: &[usize]) {
    for (j, &i) in keep.iter().enumerate() {
        // `keep` is ascending and built from valid rows, so i ≥ j and both are in range.
        if let Some(&x) = v.get(i)
            && let Some(slot) = v.get_mut(j)
        {
            *slot = x;
        }
    }
    v.truncate(keep.len());
}

fn apply_nan_policy(
    path: &Path,
    header: &PcdHeader,
    cloud: &mut PointCloud,
    policy: NanPolicy,
) -> Result<()> {
    let organised = header.height > 1;
    let org = Organization {
        width: header.width,
        height: header.height,
    };
    let Some(first) = cloud.first_non_finite() else {
        cloud.organization = organised.then_some(org);
        return Ok(());
    };
    let drop = match policy {
        NanPolicy::Keep => false,
        NanPolicy::Drop => true,
        NanPolicy::Auto if organised => true,
        NanPolicy::Auto | NanPolicy::Error => {
            return Err(Error::NonFinite {
                path: path.to_path_buf(),
                index: first,
                value: cloud.positions.get(first).copied().unwrap_or_default(),
            });
        }
    };
    if !drop {
        cloud.organization = organised.then_some(org);
        return Ok(());
    }
    let keep: Vec<usize> = cloud
        .positions
        .iter()
        .enumerate()
        .filter(|(_, p)| p.iter().all(|v| v.is_finite()))
        .map(|(i, _)| i)
        .collect();
    if keep.is_empty() {
        return Err(Error::Empty {
            path: path.to_path_buf(),
            detail: format!("all {} points have non-finite coordinates", cloud.len()),
        });
    }
    compact(&mut cloud.positions, &keep);
    if let Some(v) = cloud.colors.as_mut() {
        compact(v, &keep);
    }
    if let Some(v) = cloud.normals.as_mut() {
        compact(v, &keep);
    }
    if let Some(v) = cloud.curvature.as_mut() {
        compact(v, &keep);
    }
    if let Some(v) = cloud.labels.as_mut() {
        compact(v, &keep);
    }
    if let Some(v) = cloud.instances.as_mut() {
        compact(v, &keep);
    }
    for f in &mut cloud.fields {
        compact(&mut f.values, &keep);
    }
    cloud.organization = None;
    cloud.source_index = Some(keep);
    Ok(())
}

/// Encodes one ascii token as the little-endian bytes of its field's storage type.
fn encode_token(f: &PcdField, tok: &str, out: &mut [u8]) -> std::result::Result<(), String> {
    let Some(kind) = f.kind.filter(|_| !f.is_padding()) else {
        return Ok(());
    };
    let int = |lo: f64, hi: f64| -> std::result::Result<i64, String> {
        let v = match tok.parse::<i64>() {
            Ok(v) => v as f64,
            Err(_) => tok
                .parse::<f64>()
                .map_err(|_| format!("`{tok}` is not a number"))?,
        };
        if v.fract() != 0.0 || v < lo || v > hi {
            return Err(format!(
                "`{tok}` does not fit field `{}` ({kind:?})",
                f.name
            ));
        }
        Ok(v as i64)
    };
    match kind {
        ScalarKind::F32 => {
            let packed_colour = (f.name == "rgb" || f.name == "rgba")
                && !tok.is_empty()
                && tok.bytes().all(|b| b.is_ascii_digit());
            let bytes = if packed_colour {
                // PCL writes float-packed colours in ascii as their 32 bits in decimal.
                tok.parse::<u32>()
                    .map_err(|_| format!("`{tok}` is not a packed colour"))?
                    .to_le_bytes()
            } else {
                tok.parse::<f32>()
                    .map_err(|_| format!("`{tok}` is not a number"))?
                    .to_le_bytes()
            };
            out.copy_from_slice(&bytes);
        }
        ScalarKind::F64 => out.copy_from_slice(
            &tok.parse::<f64>()
                .map_err(|_| format!("`{tok}` is not a number"))?
                .to_le_bytes(),
        ),
        ScalarKind::I8 => out.copy_from_slice(&(int(-128.0, 127.0)? as i8).to_le_bytes()),
        ScalarKind::U8 => out.copy_from_slice(&(int(0.0, 255.0)? as u8).to_le_bytes()),
        ScalarKind::I16 => out.copy_from_slice(&(int(-32768.0, 32767.0)? as i16).to_le_bytes()),
        ScalarKind::U16 => out.copy_from_slice(&(int(0.0, 65535.0)? as u16).to_le_bytes()),
        ScalarKind::I32 => out.copy_from_slice(
            &(int(f64::from(i32::MIN), f64::from(i32::MAX))? as i32).to_le_bytes(),
        ),
        ScalarKind::U32 => {
            out.copy_from_slice(&(int(0.0, f64::from(u32::MAX))? as u32).to_le_bytes())
        }
    }
    Ok(())
}

/// Parses an ascii body into row-major binary records, so one decoder serves all encodings.
fn ascii_records(path: &Path, bytes: &[u8], header: &PcdHeader) -> Result<Vec<u8>> {
    let n = header.points;
    let body = bytes.get(header.data_offset..).unwrap_or_default();
    let tokens_per_row: usize = header.fields.iter().map(|f| f.count).sum();
    // Every value needs at least one character and one separator: reject lying headers early.
    let min_bytes = n
        .saturating_mul(tokens_per_row)
        .saturating_mul(2)
        .saturating_sub(1);
    if body.len() < min_bytes {
        return Err(truncated(
            path,
            format!(
                "ascii body holds {} bytes, too few for POINTS {n} rows of {tokens_per_row} values",
                body.len()
            ),
        ));
    }
    if header.record_size > 8 * tokens_per_row {
        return Err(unsupported(
            path,
            format!(
                "ascii records of {} bytes for {tokens_per_row} values (padding wider than 8 bytes)",
                header.record_size
            ),
        ));
    }
    let header_lines = bytes
        .get(..header.data_offset)
        .unwrap_or_default()
        .iter()
        .filter(|&&b| b == b'\n')
        .count();
    let rs = header.record_size;
    let mut rec = vec![0u8; n * rs];
    let mut row = 0usize;
    for (k, raw) in body.split(|&b| b == b'\n').enumerate() {
        let line_no = header_lines + k + 1;
        let line = std::str::from_utf8(raw)
            .map_err(|_| malformed(path, format!("line {line_no} is not text")))?
            .trim();
        if line.is_empty() {
            continue;
        }
        if row == n {
            return Err(malformed(
                path,
                format!("line {line_no}: more data rows than POINTS {n}"),
            ));
        }
        let out = rec.get_mut(row * rs..(row + 1) * rs).unwrap_or_default();
        let mut toks = line.split_ascii_whitespace();
        let mut seen = 0usize;
        for f in &header.fields {
            for e in 0..f.count {
                let tok = toks.next().ok_or_else(|| {
                    malformed(
                        path,
                        format!("line {line_no}: {seen} values, expected {tokens_per_row}"),
                    )
                })?;
                seen += 1;
                let at = f.offset + e * f.size;
                if let Some(dst) = out.get_mut(at..at + f.size) {
                    encode_token(f, tok, dst).map_err(|d| {
                        malformed(path, format!("line {line_no}, field `{}`: {d}", f.name))
                    })?;
                }
            }
        }
        if toks.next().is_some() {
            return Err(malformed(
                path,
                format!(
                    "line {line_no}: more than the {tokens_per_row} values the header declares"
                ),
            ));
        }
        row += 1;
    }
    if row < n {
        return Err(truncated(
            path,
            format!("ascii body holds {row} of the {n} rows declared by POINTS"),
        ));
    }
    Ok(rec)
}

// ---------------------------------------------------------------------------------------------
// Writer

/// Options for [`write_cloud_with`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PcdWriteOptions {
    /// Body encoding.
    pub encoding: PcdEncoding,
    /// `VIEWPOINT` orientation quaternion (qw qx qy qz); the translation comes from the cloud.
    pub viewpoint_orientation: [f64; 4],
}

impl Default for PcdWriteOptions {
    fn default() -> Self {
        PcdWriteOptions {
            encoding: PcdEncoding::Binary,
            viewpoint_orientation: [1.0, 0.0, 0.0, 0.0],
        }
    }
}

/// Where the values of one written element come from.
enum Src<'a> {
    Pos(&'a [[f64; 3]], usize),
    Vec3(&'a [[f64; 3]], usize),
    Scalars(&'a [f64]),
    Ints(&'a [i32]),
    Packed(Vec<u32>),
}

impl Src<'_> {
    fn f64_at(&self, i: usize) -> f64 {
        match self {
            Src::Pos(v, a) | Src::Vec3(v, a) => v.get(i).map_or(0.0, |p| p[*a]),
            Src::Scalars(v) => v.get(i).copied().unwrap_or(0.0),
            Src::Ints(v) => v.get(i).map_or(0.0, |&x| f64::from(x)),
            Src::Packed(v) => v.get(i).map_or(0.0, |&x| f64::from(x)),
        }
    }
}

struct OutField<'a> {
    name: String,
    type_char: char,
    size: usize,
    /// One source per element (COUNT = len).
    elems: Vec<Src<'a>>,
}

fn all_f32_exact(values: impl Iterator<Item = f64>) -> bool {
    values
        .into_iter()
        .all(|v| v.is_nan() || f64::from(v as f32) == v)
}

fn valid_name(name: &str) -> bool {
    !name.is_empty() && !name.chars().any(|c| c.is_whitespace())
}

fn plan_fields<'a>(path: &Path, cloud: &'a PointCloud) -> Result<Vec<OutField<'a>>> {
    let invalid = |d: String| Error::InvalidInput(format!("{}: {d}", path.display()));
    let mut out: Vec<OutField<'a>> = Vec::new();
    let pos_f8 = !matches!(cloud.position_kind, None | Some(ScalarKind::F32));
    for (a, name) in ["x", "y", "z"].iter().enumerate() {
        out.push(OutField {
            name: (*name).into(),
            type_char: 'F',
            size: if pos_f8 { 8 } else { 4 },
            elems: vec![Src::Pos(&cloud.positions, a)],
        });
    }
    let alpha = cloud
        .field("alpha")
        .filter(|f| f.kind == ScalarKind::U8 && cloud.colors.is_some());
    if let Some(colors) = &cloud.colors {
        let packed = colors
            .iter()
            .enumerate()
            .map(|(i, c)| {
                let a = alpha
                    .and_then(|f| f.values.get(i))
                    .map_or(255u32, |&v| u32::from(v.clamp(0.0, 255.0) as u8));
                (a << 24)
                    | (u32::from(color_to_u8(c[0])) << 16)
                    | (u32::from(color_to_u8(c[1])) << 8)
                    | u32::from(color_to_u8(c[2]))
            })
            .collect();
        out.push(OutField {
            name: if alpha.is_some() { "rgba" } else { "rgb" }.into(),
            type_char: if alpha.is_some() { 'U' } else { 'F' },
            size: 4,
            elems: vec![Src::Packed(packed)],
        });
    }
    if let Some(normals) = &cloud.normals {
        let f8 = !all_f32_exact(normals.iter().flatten().copied());
        for (a, name) in ["normal_x", "normal_y", "normal_z"].iter().enumerate() {
            out.push(OutField {
                name: (*name).into(),
                type_char: 'F',
                size: if f8 { 8 } else { 4 },
                elems: vec![Src::Vec3(normals, a)],
            });
        }
    }
    if let Some(c) = &cloud.curvature {
        out.push(OutField {
            name: "curvature".into(),
            type_char: 'F',
            size: if all_f32_exact(c.iter().copied()) {
                4
            } else {
                8
            },
            elems: vec![Src::Scalars(c)],
        });
    }
    for (name, ints) in [("label", &cloud.labels), ("instance", &cloud.instances)] {
        if let Some(v) = ints {
            out.push(OutField {
                name: name.into(),
                type_char: if v.iter().all(|&x| x >= 0) { 'U' } else { 'I' },
                size: 4,
                elems: vec![Src::Ints(v)],
            });
        }
    }
    // Extra fields, grouping `f_0 … f_{n-1}` of one kind back into a COUNT n field.
    let extras: Vec<&ScalarField> = cloud
        .fields
        .iter()
        .filter(|f| !(alpha.is_some() && f.name == "alpha"))
        .collect();
    let mut k = 0;
    while let Some(f) = extras.get(k) {
        let (type_char, size) = type_and_size(f.kind);
        let mut group = 1;
        if let Some(base) = f.name.strip_suffix("_0") {
            while extras
                .get(k + group)
                .is_some_and(|g| g.kind == f.kind && g.name == format!("{base}_{group}"))
            {
                group += 1;
            }
        }
        let name = if group > 1 {
            f.name.strip_suffix("_0").unwrap_or(&f.name).to_string()
        } else {
            f.name.clone()
        };
        let mut elems = Vec::with_capacity(group);
        for g in extras.get(k..k + group).unwrap_or_default() {
            if !matches!(g.kind, ScalarKind::F32 | ScalarKind::F64) {
                let (lo, hi) = match g.kind {
                    ScalarKind::I8 => (-128.0, 127.0),
                    ScalarKind::U8 => (0.0, 255.0),
                    ScalarKind::I16 => (-32768.0, 32767.0),
                    ScalarKind::U16 => (0.0, 65535.0),
                    ScalarKind::I32 => (f64::from(i32::MIN), f64::from(i32::MAX)),
                    _ => (0.0, f64::from(u32::MAX)),
                };
                if let Some((i, v)) = g
                    .values
                    .iter()
                    .enumerate()
                    .find(|(_, v)| !(v.fract() == 0.0 && **v >= lo && **v <= hi))
                {
                    return Err(invalid(format!(
                        "field `{}` row {i} holds {v}, which a {:?} field cannot store",
                        g.name, g.kind
                    )));
                }
            }
            elems.push(Src::Scalars(&g.values));
        }
        out.push(OutField {
            name,
            type_char,
            size,
            elems,
        });
        k += group;
    }
    for (i, f) in out.iter().enumerate() {
        if !valid_name(&f.name) {
            return Err(invalid(format!(
                "field name `{}` cannot be written to PCD",
                f.name
            )));
        }
        if out.iter().skip(i + 1).any(|g| g.name == f.name) {
            return Err(invalid(format!(
                "two fields would be written as `{}` (an extra field clashes with a standard one)",
                f.name
            )));
        }
    }
    Ok(out)
}

fn put(buf: &mut Vec<u8>, type_char: char, size: usize, src: &Src, i: usize) {
    if let Src::Packed(v) = src {
        buf.extend_from_slice(&v.get(i).copied().unwrap_or(0).to_le_bytes());
        return;
    }
    let v = src.f64_at(i);
    match (type_char, size) {
        ('F', 4) => buf.extend_from_slice(&(v as f32).to_le_bytes()),
        ('F', _) => buf.extend_from_slice(&v.to_le_bytes()),
        ('I', 1) => buf.extend_from_slice(&(v as i8).to_le_bytes()),
        ('U', 1) => buf.extend_from_slice(&(v as u8).to_le_bytes()),
        ('I', 2) => buf.extend_from_slice(&(v as i16).to_le_bytes()),
        ('U', 2) => buf.extend_from_slice(&(v as u16).to_le_bytes()),
        ('I', _) => buf.extend_from_slice(&(v as i32).to_le_bytes()),
        _ => buf.extend_from_slice(&(v as u32).to_le_bytes()),
    }
}

/// Writes `v` the way PCL's ASCII writer does: plain decimals in a sane range, exponent otherwise,
/// and `nan` / `inf` spelled out. Generic so that f32 fields keep their shortest f32 spelling.
fn fmt_float<T>(s: &mut String, v: T)
where
    T: Copy + Into<f64> + std::fmt::Display + std::fmt::LowerExp,
{
    use std::fmt::Write as _;
    let x: f64 = v.into();
    let a = x.abs();
    let _ = if x.is_nan() {
        write!(s, "nan")
    } else if x.is_infinite() {
        write!(s, "{}", if x > 0.0 { "inf" } else { "-inf" })
    } else if a == 0.0 || (1e-5..1e7).contains(&a) {
        write!(s, "{v}")
    } else {
        write!(s, "{v:e}")
    };
}

/// Writes a cloud as PCD with an identity `VIEWPOINT` orientation.
pub fn write_cloud(
    path: &Path,
    w: &mut dyn Write,
    cloud: &PointCloud,
    encoding: PcdEncoding,
) -> Result<()> {
    write_cloud_with(
        path,
        w,
        cloud,
        &PcdWriteOptions {
            encoding,
            ..Default::default()
        },
    )
}

/// Writes a cloud as PCD with explicit options (encoding and `VIEWPOINT` orientation).
///
/// `path` only names the destination in errors; the bytes go to `w`.
pub fn write_cloud_with(
    path: &Path,
    w: &mut dyn Write,
    cloud: &PointCloud,
    opts: &PcdWriteOptions,
) -> Result<()> {
    cloud
        .validate()
        .map_err(|e| Error::InvalidInput(format!("{}: {e}", path.display())))?;
    let mut fields = plan_fields(path, cloud)?;
    let n = cloud.len();
    if opts.encoding == PcdEncoding::Ascii {
        // A float-packed opaque colour is a NaN bit pattern: store it as U4 in text.
        for f in &mut fields {
            if f.name == "rgb" {
                f.type_char = 'U';
            }
        }
    }
    let (width, height) = match cloud.organization {
        Some(o) if o.width * o.height == n => (o.width, o.height),
        _ => (n, 1),
    };
    let vp = cloud.viewpoint.unwrap_or([0.0; 3]);
    let q = opts.viewpoint_orientation;
    let mut head = String::from("# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS");
    let join = |head: &mut String, f: &dyn Fn(&OutField) -> String| {
        for field in &fields {
            head.push(' ');
            head.push_str(&f(field));
        }
        head.push('\n');
    };
    join(&mut head, &|f| f.name.clone());
    head.push_str("SIZE");
    join(&mut head, &|f| f.size.to_string());
    head.push_str("TYPE");
    join(&mut head, &|f| f.type_char.to_string());
    head.push_str("COUNT");
    join(&mut head, &|f| f.elems.len().to_string());
    head.push_str(&format!("WIDTH {width}\nHEIGHT {height}\nVIEWPOINT"));
    for v in vp.iter().chain(&q) {
        head.push(' ');
        fmt_float(&mut head, *v);
    }
    let data = match opts.encoding {
        PcdEncoding::Ascii => "ascii",
        PcdEncoding::Binary => "binary",
        PcdEncoding::BinaryCompressed => "binary_compressed",
    };
    head.push_str(&format!("\nPOINTS {n}\nDATA {data}\n"));
    let io = |e| Error::io(path, e);
    w.write_all(head.as_bytes()).map_err(io)?;
    let record: usize = fields.iter().map(|f| f.size * f.elems.len()).sum();
    match opts.encoding {
        PcdEncoding::Ascii => {
            let mut s = String::with_capacity(1 << 16);
            for i in 0..n {
                let mut first = true;
                for f in &fields {
                    for src in &f.elems {
                        if !first {
                            s.push(' ');
                        }
                        first = false;
                        match (src, f.type_char, f.size) {
                            (Src::Packed(v), _, _) => {
                                s.push_str(&v.get(i).copied().unwrap_or(0).to_string())
                            }
                            (_, 'F', 4) => fmt_float(&mut s, src.f64_at(i) as f32),
                            (_, 'F', _) => fmt_float(&mut s, src.f64_at(i)),
                            _ => s.push_str(&(src.f64_at(i) as i64).to_string()),
                        }
                    }
                }
                s.push('\n');
                if s.len() > 1 << 16 {
                    w.write_all(s.as_bytes()).map_err(io)?;
                    s.clear();
                }
            }
            w.write_all(s.as_bytes()).map_err(io)?;
        }
        PcdEncoding::Binary => {
            let mut buf = Vec::with_capacity(n * record);
            for i in 0..n {
                for f in &fields {
                    for src in &f.elems {
                        put(&mut buf, f.type_char, f.size, src, i);
                    }
                }
            }
            w.write_all(&buf).map_err(io)?;
        }
        PcdEncoding::BinaryCompressed => {
            let mut buf = Vec::with_capacity(n * record);
            for f in &fields {
                for i in 0..n {
                    for src in &f.elems {
                        put(&mut buf, f.type_char, f.size, src, i);
                    }
                }
            }
            let packed = lzf::compress(&buf);
            let too_big = || {
                Error::InvalidInput(format!(
                    "{}: {} bytes are too many for a binary_compressed PCD (4 GiB limit)",
                    path.display(),
                    buf.len()
                ))
            };
            let u = u32::try_from(buf.len()).map_err(|_| too_big())?;
            let c = u32::try_from(packed.len()).map_err(|_| too_big())?;
            w.write_all(&c.to_le_bytes()).map_err(io)?;
            w.write_all(&u.to_le_bytes()).map_err(io)?;
            w.write_all(&packed).map_err(io)?;
        }
    }
    w.flush().map_err(io)?;
    Ok(())
}

/// LZF (Marc Lehmann's liblzf format, as used by PCL's `binary_compressed` bodies).
///
/// The stream is a sequence of chunks. A control byte `c < 32` is followed by `c + 1` literal
/// bytes. Otherwise `len = c >> 5` (if 7, a following byte is added) and a back-reference of
/// `len + 2` bytes starts `((c & 31) << 8 | next byte) + 1` bytes before the output end
/// (overlapping copies repeat, as in liblzf).
pub mod lzf {
    /// Largest possible expansion: a 3-byte back-reference yields 264 bytes.
    pub const MAX_RATIO: usize = 88;
    const MAX_LIT: usize = 32;
    const MAX_OFF: usize = 1 << 13;
    const MAX_REF: usize = (1 << 8) + (1 << 3);
    const HLOG: u32 = 16;

    /// Decompresses `input`, which must expand to exactly `expected` bytes.
    ///
    /// Errors (as text, wrapped by the caller with the file name) on a reference before the
    /// start, a chunk running past the input, or output longer or shorter than `expected`.
    pub fn decompress(input: &[u8], expected: usize) -> Result<Vec<u8>, String> {
        let mut out: Vec<u8> = Vec::with_capacity(expected);
        let mut ip = 0usize;
        while let Some(&ctrl) = input.get(ip) {
            ip += 1;
            let ctrl = usize::from(ctrl);
            if ctrl < 32 {
                let len = ctrl + 1;
                let lit = input
                    .get(ip..ip + len)
                    .ok_or_else(|| format!("literal run at byte {} runs past the input", ip - 1))?;
                if out.len() + len > expected {
                    return Err(format!("output exceeds the declared {expected} bytes"));
                }
                out.extend_from_slice(lit);
                ip += len;
            } else {
                let mut len = ctrl >> 5;
                if len == 7 {
                    len += usize::from(
                        *input
                            .get(ip)
                            .ok_or_else(|| "back-reference runs past the input".to_string())?,
                    );
                    ip += 1;
                }
                len += 2;
                let lo = usize::from(
                    *input
                        .get(ip)
                        .ok_or_else(|| "back-reference runs past the input".to_string())?,
                );
                ip += 1;
                let dist = ((ctrl & 0x1f) << 8) + lo + 1;
                if dist > out.len() {
                    return Err(format!(
                        "back-reference {dist} bytes back at output byte {} points before the start",
                        out.len()
                    ));
                }
                if out.len() + len > expected {
                    return Err(format!("output exceeds the declared {expected} bytes"));
                }
                // An overlapping reference (dist < len) repeats the last `dist` bytes: copy in
                // growing chunks, each already fully written.
                let start = out.len() - dist;
                let mut left = len;
                while left > 0 {
                    let c = left.min(out.len() - start);
                    out.extend_from_within(start..start + c);
                    left -= c;
                }
            }
        }
        if out.len() != expected {
            return Err(format!(
                "decompressed to {} bytes, the header declares {expected}",
                out.len()
            ));
        }
        Ok(out)
    }

    fn hash(b: &[u8]) -> usize {
        let v = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        (v.wrapping_mul(2_654_435_761) >> (32 - HLOG)) as usize
    }

    /// Compresses `input` greedily with a hash of 3-byte sequences (liblzf-compatible stream).
    pub fn compress(input: &[u8]) -> Vec<u8> {
        let n = input.len();
        let mut out = Vec::with_capacity(n / 2 + 64);
        let mut table = vec![usize::MAX; 1 << HLOG];
        let mut lit_start = 0usize;
        let mut ip = 0usize;
        let flush = |out: &mut Vec<u8>, from: usize, to: usize| {
            let mut s = from;
            while s < to {
                let len = (to - s).min(MAX_LIT);
                out.push((len - 1) as u8);
                out.extend_from_slice(&input[s..s + len]);
                s += len;
            }
        };
        while ip + 2 < n {
            let h = hash(&input[ip..ip + 3]);
            let r = table[h];
            table[h] = ip;
            if r != usize::MAX && ip - r <= MAX_OFF && input[r..r + 3] == input[ip..ip + 3] {
                let max = (n - ip).min(MAX_REF);
                let mut len = 3;
                while len < max && input[r + len] == input[ip + len] {
                    len += 1;
                }
                flush(&mut out, lit_start, ip);
                let off = ip - r - 1;
                let l = len - 2;
                if l < 7 {
                    out.push(((l << 5) | (off >> 8)) as u8);
                } else {
                    out.push(((7 << 5) | (off >> 8)) as u8);
                    out.push((l - 7) as u8);
                }
                out.push((off & 0xff) as u8);
                // Index the positions inside the match so later data can refer to them.
                let end = ip + len;
                let mut p = ip + 1;
                while p < end && p + 2 < n {
                    table[hash(&input[p..p + 3])] = p;
                    p += 1;
                }
                ip = end;
                lit_start = ip;
            } else {
                ip += 1;
            }
        }
        flush(&mut out, lit_start, n);
        out
    }
}
