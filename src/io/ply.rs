//! Stanford PLY: ascii, binary little endian and binary big endian, clouds and meshes.
//!
//! The header is parsed with `ply-rs-bw` (every scalar type and alias, comments, `obj_info`,
//! list properties). Its per-element hash-map payload decoding is far too slow for million-point
//! clouds, so the body is decoded here from a precomputed layout: for elements without list
//! properties every property sits at a fixed offset in a fixed-size row, and each property is
//! decoded as one column (in parallel); elements with lists are walked row by row. Declared
//! counts are never trusted for allocation: the body size is checked against the layout first,
//! so a header promising two billion vertices on a 1 KB file is reported as truncated at once.
//!
//! Vertex properties map onto [`PointCloud`] attributes by name:
//! `x y z`; `nx ny nz` (or `normal_x …`); colours `red green blue`, `r g b` or
//! `diffuse_red …` as uchar (÷255) or float/double in [0, 1] (`float_colors`); `curvature`;
//! labels from `label`, `class`, `classification`, `scalar_Classification`, `scalar_label`;
//! instances from `instance`, `instance_id`, `scalar_instance`, `scalar_Instance`, `segment`.
//! Labels and instances must hold integers (floats are accepted when integral); otherwise the
//! property is kept as a plain field. Every other property, `alpha` included, is kept in
//! [`PointCloud::fields`] with its storage type, so converting a file never drops data.
//!
//! The writer stores labels as `int label` and instances as `int instance`, positions in
//! `position_kind` (default float), normals, curvature and float colours as float when every
//! value is exactly representable in f32 and as double otherwise, fields in their own type.

use crate::cloud::{PointCloud, ScalarField, ScalarKind, color_from_u8, color_to_u8};
use crate::error::{Error, Result};
use crate::io::{ReadOptions, apply_nan_policy, wio};
use crate::mesh::TriangleMesh;
use rayon::prelude::*;
use std::io::Write;
use std::path::Path;

const FMT: &str = "PLY";

/// How a PLY body is stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PlyEncoding {
    /// Text, one element row per line.
    Ascii,
    /// Packed little-endian rows (the common choice; the default for writing).
    #[default]
    BinaryLittleEndian,
    /// Packed big-endian rows.
    BinaryBigEndian,
}

impl PlyEncoding {
    /// The keyword used in the `format` header line.
    pub fn keyword(self) -> &'static str {
        match self {
            PlyEncoding::Ascii => "ascii",
            PlyEncoding::BinaryLittleEndian => "binary_little_endian",
            PlyEncoding::BinaryBigEndian => "binary_big_endian",
        }
    }
}

/// Type of one PLY property.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PropType {
    /// A single value.
    Scalar(ScalarKind),
    /// A count followed by that many items.
    List {
        /// Type of the leading count.
        count: ScalarKind,
        /// Type of each item.
        item: ScalarKind,
    },
}

/// One property of an element, in header order.
#[derive(Debug, Clone, PartialEq)]
pub struct Property {
    /// Name as written in the header.
    pub name: String,
    /// Its storage type.
    pub ty: PropType,
}

/// One element (`vertex`, `face`, …) as declared by the header.
#[derive(Debug, Clone, PartialEq)]
pub struct Element {
    /// Element name.
    pub name: String,
    /// Declared number of rows (untrusted until checked against the body).
    pub count: usize,
    /// Properties in header order.
    pub properties: Vec<Property>,
}

impl Element {
    /// Row size in bytes when the element has no list property.
    pub fn fixed_stride(&self) -> Option<usize> {
        self.properties
            .iter()
            .map(|p| match p.ty {
                PropType::Scalar(k) => Some(kind_size(k)),
                PropType::List { .. } => None,
            })
            .sum()
    }

    /// Smallest possible binary row (every list empty).
    fn min_stride(&self) -> usize {
        self.properties
            .iter()
            .map(|p| match p.ty {
                PropType::Scalar(k) | PropType::List { count: k, .. } => kind_size(k),
            })
            .sum()
    }
}

/// A parsed PLY header with the byte offset at which the body starts.
#[derive(Debug, Clone, PartialEq)]
pub struct Header {
    /// Body encoding.
    pub encoding: PlyEncoding,
    /// Elements in file order.
    pub elements: Vec<Element>,
    /// Offset of the first body byte (just after `end_header\n`).
    pub body_offset: usize,
    /// Number of header lines, so ascii body errors can give file line numbers.
    pub header_lines: usize,
}

impl Header {
    /// (name, declared count) of every element, in order.
    pub fn element_counts(&self) -> Vec<(String, usize)> {
        self.elements
            .iter()
            .map(|e| (e.name.clone(), e.count))
            .collect()
    }

    /// Declared number of faces, when there is a `face` element.
    pub fn face_count(&self) -> Option<usize> {
        self.elements
            .iter()
            .find(|e| e.name == "face")
            .map(|e| e.count)
    }

    /// Index of the vertex element: the one named `vertex`, else the first with x, y and z.
    pub fn vertex_element(&self) -> Option<usize> {
        self.elements
            .iter()
            .position(|e| e.name == "vertex")
            .or_else(|| {
                self.elements.iter().position(|e| {
                    ["x", "y", "z"]
                        .iter()
                        .all(|n| e.properties.iter().any(|p| p.name == *n))
                })
            })
    }
}

/// Bytes per value of a scalar type.
pub fn kind_size(k: ScalarKind) -> usize {
    match k {
        ScalarKind::I8 | ScalarKind::U8 => 1,
        ScalarKind::I16 | ScalarKind::U16 => 2,
        ScalarKind::I32 | ScalarKind::U32 | ScalarKind::F32 => 4,
        ScalarKind::F64 => 8,
    }
}

/// The canonical PLY type name of a scalar type.
pub fn kind_name(k: ScalarKind) -> &'static str {
    match k {
        ScalarKind::I8 => "char",
        ScalarKind::U8 => "uchar",
        ScalarKind::I16 => "short",
        ScalarKind::U16 => "ushort",
        ScalarKind::I32 => "int",
        ScalarKind::U32 => "uint",
        ScalarKind::F32 => "float",
        ScalarKind::F64 => "double",
    }
}

fn from_ply_type(t: &ply_rs_bw::ply::ScalarType) -> ScalarKind {
    use ply_rs_bw::ply::ScalarType as S;
    match t {
        S::Char => ScalarKind::I8,
        S::UChar => ScalarKind::U8,
        S::Short => ScalarKind::I16,
        S::UShort => ScalarKind::U16,
        S::Int => ScalarKind::I32,
        S::UInt => ScalarKind::U32,
        S::Float => ScalarKind::F32,
        S::Double => ScalarKind::F64,
    }
}

fn malformed(path: &Path, detail: impl Into<String>) -> Error {
    Error::Malformed {
        path: path.to_path_buf(),
        format: FMT,
        detail: detail.into(),
    }
}

fn truncated(path: &Path, detail: impl Into<String>) -> Error {
    Error::Truncated {
        path: path.to_path_buf(),
        format: FMT,
        detail: detail.into(),
    }
}

/// Parses the header of a PLY file held in memory.
///
/// ply-rs-bw parses it first. It refuses some headers that other tools write and read
/// (a non-UTF-8 comment, a blank or indented line, `format ascii 1`, property names with a
/// dot or a leading digit, upper-case type names) and silently merges properties declared
/// twice under one name; in those cases the header is parsed by [`parse_header_lenient`],
/// whose error (with its line number) is the one reported when both refuse.
pub fn parse_header(path: &Path, bytes: &[u8]) -> Result<Header> {
    if !bytes.starts_with(b"ply") {
        return Err(malformed(
            path,
            "line 1: the file does not start with the `ply` magic line",
        ));
    }
    match parse_header_ply_rs(bytes) {
        Some(h) => Ok(h),
        None => parse_header_lenient(path, bytes),
    }
}

fn kind_from_name(t: &str) -> Option<ScalarKind> {
    Some(match t.to_ascii_lowercase().as_str() {
        "char" | "int8" => ScalarKind::I8,
        "uchar" | "uint8" => ScalarKind::U8,
        "short" | "int16" => ScalarKind::I16,
        "ushort" | "uint16" => ScalarKind::U16,
        "int" | "int32" => ScalarKind::I32,
        "uint" | "uint32" => ScalarKind::U32,
        "float" | "float32" => ScalarKind::F32,
        "double" | "float64" => ScalarKind::F64,
        _ => return None,
    })
}

/// Pomona's own header parser: line by line, tolerant of blank and indented lines, non-UTF-8
/// comments and any non-blank property name; keeps repeated names as separate properties.
pub fn parse_header_lenient(path: &Path, bytes: &[u8]) -> Result<Header> {
    let mut pos = 0;
    let mut line_no = 0;
    let mut encoding = None;
    let mut elements: Vec<Element> = Vec::new();
    while pos < bytes.len() {
        let end = bytes[pos..]
            .iter()
            .position(|&b| b == b'\n')
            .map_or(bytes.len(), |k| pos + k);
        let raw = &bytes[pos..end];
        pos = (end + 1).min(bytes.len());
        line_no += 1;
        let line = String::from_utf8_lossy(raw);
        let mut t = line.split_whitespace();
        let Some(kw) = t.next() else {
            continue;
        };
        let bad = |what: String| malformed(path, format!("line {line_no}: {what}"));
        match kw {
            "ply" if line_no == 1 => {}
            "comment" | "obj_info" => {}
            "format" => {
                encoding = Some(match t.next() {
                    Some("ascii") => PlyEncoding::Ascii,
                    Some("binary_little_endian") => PlyEncoding::BinaryLittleEndian,
                    Some("binary_big_endian") => PlyEncoding::BinaryBigEndian,
                    other => {
                        return Err(bad(format!(
                            "unknown format `{}` (ascii, binary_little_endian or \
                             binary_big_endian)",
                            other.unwrap_or("")
                        )));
                    }
                });
            }
            "element" => {
                let (Some(name), Some(count)) = (t.next(), t.next()) else {
                    return Err(bad("`element` needs a name and a count".into()));
                };
                let count = count.parse::<usize>().map_err(|_| {
                    bad(format!(
                        "element count `{count}` is not a non-negative integer"
                    ))
                })?;
                elements.push(Element {
                    name: name.to_string(),
                    count,
                    properties: Vec::new(),
                });
            }
            "property" => {
                let words: Vec<&str> = t.collect();
                let ty = match words.as_slice() {
                    ["list", c, i, _] => {
                        let (Some(count), Some(item)) = (kind_from_name(c), kind_from_name(i))
                        else {
                            return Err(bad(format!("unknown list types `{c} {i}`")));
                        };
                        PropType::List { count, item }
                    }
                    [k, _] => PropType::Scalar(
                        kind_from_name(k)
                            .ok_or_else(|| bad(format!("unknown property type `{k}`")))?,
                    ),
                    _ => return Err(bad(format!("cannot parse `{}`", line.trim()))),
                };
                let name = words.last().copied().unwrap_or_default().to_string();
                let Some(e) = elements.last_mut() else {
                    return Err(bad("`property` before any `element`".into()));
                };
                e.properties.push(Property { name, ty });
            }
            "end_header" => {
                let Some(encoding) = encoding else {
                    return Err(malformed(path, "bad header: no `format` line"));
                };
                return Ok(Header {
                    encoding,
                    elements,
                    body_offset: pos,
                    header_lines: line_no,
                });
            }
            other => {
                return Err(bad(format!(
                    "unknown header keyword `{}`",
                    other.chars().take(40).collect::<String>()
                )));
            }
        }
    }
    Err(malformed(
        path,
        format!("bad header: no `end_header` line (file ends at line {line_no})"),
    ))
}

/// The header as ply-rs-bw reads it; `None` when it refuses it or merged repeated names.
fn parse_header_ply_rs(bytes: &[u8]) -> Option<Header> {
    let parser = ply_rs_bw::parser::Parser::<ply_rs_bw::ply::DefaultElement>::new();
    let mut reader = ply_rs_bw::parser::Reader::new(std::io::Cursor::new(bytes));
    let header = parser.read_header(&mut reader).ok()?;
    let body_offset = usize::try_from(reader.get_ref().position()).unwrap_or(bytes.len());
    let head = bytes.get(..body_offset).unwrap_or(bytes);
    let header_text = String::from_utf8_lossy(head);
    let header_lines = header_text.lines().count();
    // ply-rs-bw keys elements and properties by name; a repeated name would silently collapse
    // two columns into one and shift every later offset, so count the declarations ourselves.
    let declared = |kw: &str| {
        header_text
            .lines()
            .filter(|l| l.split_whitespace().next() == Some(kw))
            .count()
    };
    let n_props: usize = header.elements.values().map(|e| e.properties.len()).sum();
    if declared("element") != header.elements.len() || declared("property") != n_props {
        return None;
    }
    let encoding = match header.encoding {
        ply_rs_bw::ply::Encoding::Ascii => PlyEncoding::Ascii,
        ply_rs_bw::ply::Encoding::BinaryLittleEndian => PlyEncoding::BinaryLittleEndian,
        ply_rs_bw::ply::Encoding::BinaryBigEndian => PlyEncoding::BinaryBigEndian,
    };
    let elements = header
        .elements
        .values()
        .map(|e| Element {
            name: e.name.clone(),
            count: e.count,
            properties: e
                .properties
                .values()
                .map(|p| Property {
                    name: p.name.clone(),
                    ty: match &p.data_type {
                        ply_rs_bw::ply::PropertyType::Scalar(s) => {
                            PropType::Scalar(from_ply_type(s))
                        }
                        ply_rs_bw::ply::PropertyType::List(c, i) => PropType::List {
                            count: from_ply_type(c),
                            item: from_ply_type(i),
                        },
                    },
                })
                .collect(),
        })
        .collect();
    Some(Header {
        encoding,
        elements,
        body_offset,
        header_lines,
    })
}

// ---------------------------------------------------------------------------------------------
// Body decoding
// ---------------------------------------------------------------------------------------------

/// One list property of every row: flattened items and each row's (start, length).
type ListData = (Vec<f64>, Vec<(usize, usize)>);

/// Decoded scalar columns of one element (lists are kept only when asked for).
struct Decoded {
    /// One column per scalar property (empty vector for list properties).
    columns: Vec<Vec<f64>>,
    /// For the requested list property: flattened items and per-row (start, len).
    list: Option<ListData>,
}

impl Decoded {
    /// Empty buffers for `elem`, reserved for `cap` rows (callers bound `cap` by the bytes left,
    /// so a header that lies about its counts cannot make us allocate).
    fn with_capacity(elem: &Element, cap: usize, list_prop: Option<usize>) -> Decoded {
        let columns = elem
            .properties
            .iter()
            .map(|p| match p.ty {
                PropType::Scalar(_) => Vec::with_capacity(cap),
                PropType::List { .. } => Vec::new(),
            })
            .collect();
        let list = list_prop.map(|_| (Vec::with_capacity(cap * 3), Vec::with_capacity(cap)));
        Decoded { columns, list }
    }
}

/// Reads one binary scalar at `pos`; `None` when the body ends first.
#[inline]
fn read_bin(body: &[u8], pos: usize, kind: ScalarKind, big: bool) -> Option<f64> {
    macro_rules! rd {
        ($t:ty, $n:expr) => {{
            let b: [u8; $n] = body.get(pos..pos + $n)?.try_into().ok()?;
            if big {
                <$t>::from_be_bytes(b) as f64
            } else {
                <$t>::from_le_bytes(b) as f64
            }
        }};
    }
    Some(match kind {
        ScalarKind::I8 => rd!(i8, 1),
        ScalarKind::U8 => rd!(u8, 1),
        ScalarKind::I16 => rd!(i16, 2),
        ScalarKind::U16 => rd!(u16, 2),
        ScalarKind::I32 => rd!(i32, 4),
        ScalarKind::U32 => rd!(u32, 4),
        ScalarKind::F32 => rd!(f32, 4),
        ScalarKind::F64 => rd!(f64, 8),
    })
}

/// Decodes one fixed-offset column from `n` fixed-size rows (`rows.len() >= n * stride`).
fn decode_column(
    rows: &[u8],
    n: usize,
    stride: usize,
    off: usize,
    kind: ScalarKind,
    big: bool,
) -> Vec<f64> {
    macro_rules! col {
        ($t:ty, $n:expr) => {{
            rows.chunks_exact(stride)
                .take(n)
                .map(|r| {
                    let mut b = [0u8; $n];
                    b.copy_from_slice(&r[off..off + $n]);
                    if big {
                        <$t>::from_be_bytes(b) as f64
                    } else {
                        <$t>::from_le_bytes(b) as f64
                    }
                })
                .collect()
        }};
    }
    match kind {
        ScalarKind::I8 => col!(i8, 1),
        ScalarKind::U8 => col!(u8, 1),
        ScalarKind::I16 => col!(i16, 2),
        ScalarKind::U16 => col!(u16, 2),
        ScalarKind::I32 => col!(i32, 4),
        ScalarKind::U32 => col!(u32, 4),
        ScalarKind::F32 => col!(f32, 4),
        ScalarKind::F64 => col!(f64, 8),
    }
}

/// Binary body cursor.
struct BinBody<'a> {
    path: &'a Path,
    body: &'a [u8],
    pos: usize,
    big: bool,
    /// File offset of `body[0]`, for messages.
    base: usize,
}

impl BinBody<'_> {
    /// Checks that `elem` can fit at all before anything is allocated for it.
    fn check_room(&self, elem: &Element) -> Result<()> {
        let left = self.body.len().saturating_sub(self.pos);
        let min = elem.min_stride();
        let need = elem.count.checked_mul(min);
        if need.is_none_or(|need| need > left) {
            let rows_fit = left.checked_div(min).unwrap_or(0);
            return Err(truncated(
                self.path,
                format!(
                    "element {} declares {} rows of at least {min} bytes but only {left} bytes \
                     remain after byte {} (room for {rows_fit} rows)",
                    elem.name,
                    elem.count,
                    self.base + self.pos
                ),
            ));
        }
        Ok(())
    }

    fn end_err(&self, elem: &Element, row: usize, at: usize) -> Error {
        truncated(
            self.path,
            format!(
                "element {} row {row} of {} runs past the end of the file at byte {}",
                elem.name,
                elem.count,
                self.base + at
            ),
        )
    }

    /// Decodes (or with `keep == false` just skips) one element.
    fn element(&mut self, elem: &Element, keep: bool, list_prop: Option<usize>) -> Result<Decoded> {
        self.check_room(elem)?;
        let nprops = elem.properties.len();
        if let Some(stride) = elem.fixed_stride() {
            let n = elem.count;
            let len = n * stride; // checked by check_room
            let rows = &self.body[self.pos..self.pos + len];
            self.pos += len;
            if !keep {
                return Ok(Decoded {
                    columns: vec![Vec::new(); nprops],
                    list: None,
                });
            }
            let mut offs = Vec::with_capacity(nprops);
            let mut o = 0;
            for p in &elem.properties {
                offs.push(o);
                if let PropType::Scalar(k) = p.ty {
                    o += kind_size(k);
                }
            }
            let big = self.big;
            let columns = elem
                .properties
                .par_iter()
                .zip(offs.par_iter())
                .map(|(p, &off)| match p.ty {
                    PropType::Scalar(k) => decode_column(rows, n, stride, off, k, big),
                    PropType::List { .. } => Vec::new(),
                })
                .collect();
            return Ok(Decoded {
                columns,
                list: None,
            });
        }
        // Rows with lists: walk them. Capacity is bounded by the room check above.
        let cap = if keep { elem.count } else { 0 };
        let Decoded {
            mut columns,
            mut list,
        } = Decoded::with_capacity(elem, cap, list_prop);
        for row in 0..elem.count {
            for (j, p) in elem.properties.iter().enumerate() {
                match p.ty {
                    PropType::Scalar(k) => {
                        let v = read_bin(self.body, self.pos, k, self.big)
                            .ok_or_else(|| self.end_err(elem, row, self.pos))?;
                        self.pos += kind_size(k);
                        if keep {
                            columns[j].push(v);
                        }
                    }
                    PropType::List { count, item } => {
                        let c = read_bin(self.body, self.pos, count, self.big)
                            .ok_or_else(|| self.end_err(elem, row, self.pos))?;
                        if !(c >= 0.0 && c.fract() == 0.0) {
                            return Err(malformed(
                                self.path,
                                format!(
                                    "element {} row {row}: list `{}` has count {c} at byte {}",
                                    elem.name,
                                    p.name,
                                    self.base + self.pos
                                ),
                            ));
                        }
                        self.pos += kind_size(count);
                        let c = c as usize;
                        let isz = kind_size(item);
                        let end = c
                            .checked_mul(isz)
                            .and_then(|b| self.pos.checked_add(b))
                            .filter(|&e| e <= self.body.len())
                            .ok_or_else(|| self.end_err(elem, row, self.body.len()))?;
                        if keep
                            && list_prop == Some(j)
                            && let Some((items, spans)) = list.as_mut()
                        {
                            spans.push((items.len(), c));
                            for t in 0..c {
                                let v = read_bin(self.body, self.pos + t * isz, item, self.big)
                                    .ok_or_else(|| self.end_err(elem, row, end))?;
                                items.push(v);
                            }
                        }
                        self.pos = end;
                    }
                }
            }
        }
        Ok(Decoded { columns, list })
    }
}

/// Ascii body cursor: whitespace-separated tokens.
struct AsciiBody<'a> {
    path: &'a Path,
    body: &'a [u8],
    pos: usize,
    /// File line of `body[0]`.
    first_line: usize,
}

impl<'a> AsciiBody<'a> {
    fn line_of(&self, at: usize) -> usize {
        let at = at.min(self.body.len());
        self.first_line + self.body[..at].iter().filter(|&&b| b == b'\n').count()
    }

    fn next_token(&mut self) -> Option<(usize, &'a [u8])> {
        let b = self.body;
        let mut i = self.pos;
        while i < b.len() && b[i].is_ascii_whitespace() {
            i += 1;
        }
        if i >= b.len() {
            self.pos = i;
            return None;
        }
        let start = i;
        while i < b.len() && !b[i].is_ascii_whitespace() {
            i += 1;
        }
        self.pos = i;
        Some((start, &b[start..i]))
    }

    fn value(&mut self, elem: &Element, row: usize, prop: &str, kind: ScalarKind) -> Result<f64> {
        let Some((at, tok)) = self.next_token() else {
            return Err(truncated(
                self.path,
                format!(
                    "element {} row {row} of {}: the file ends before property `{prop}` \
                     (line {})",
                    elem.name,
                    elem.count,
                    self.line_of(self.body.len())
                ),
            ));
        };
        let text = std::str::from_utf8(tok).unwrap_or("");
        let bad = |why: &str| {
            malformed(
                self.path,
                format!(
                    "line {}: element {} row {row} property `{prop}`: `{}` {why}",
                    self.line_of(at),
                    elem.name,
                    String::from_utf8_lossy(tok)
                ),
            )
        };
        match kind {
            ScalarKind::F32 => text
                .parse::<f32>()
                .map(f64::from)
                .map_err(|_| bad("is not a number")),
            ScalarKind::F64 => text.parse::<f64>().map_err(|_| bad("is not a number")),
            _ => {
                let v = match text.parse::<i64>() {
                    Ok(i) => i as f64,
                    Err(_) => text
                        .parse::<f64>()
                        .ok()
                        .filter(|v| v.fract() == 0.0)
                        .ok_or_else(|| bad("is not an integer"))?,
                };
                let (lo, hi) = int_range(kind);
                if v < lo || v > hi {
                    return Err(bad(&format!("is out of range for {}", kind_name(kind))));
                }
                Ok(v)
            }
        }
    }

    fn element(&mut self, elem: &Element, keep: bool, list_prop: Option<usize>) -> Result<Decoded> {
        // Each value takes at least two bytes (a digit and a separator): cap reservations.
        let room = self.body.len().saturating_sub(self.pos) / 2 / elem.properties.len().max(1) + 1;
        let cap = if keep { elem.count.min(room) } else { 0 };
        let Decoded {
            mut columns,
            mut list,
        } = Decoded::with_capacity(elem, cap, list_prop);
        for row in 0..elem.count {
            for (j, p) in elem.properties.iter().enumerate() {
                match p.ty {
                    PropType::Scalar(k) => {
                        let v = self.value(elem, row, &p.name, k)?;
                        if keep {
                            columns[j].push(v);
                        }
                    }
                    PropType::List { count, item } => {
                        let c = self.value(elem, row, &p.name, count)?;
                        if c < 0.0 {
                            return Err(malformed(
                                self.path,
                                format!(
                                    "line {}: element {} row {row}: negative list count",
                                    self.line_of(self.pos),
                                    elem.name
                                ),
                            ));
                        }
                        let c = c as usize;
                        let store = keep && list_prop == Some(j);
                        if let Some((items, spans)) = list.as_mut().filter(|_| store) {
                            spans.push((items.len(), c));
                        }
                        for _ in 0..c {
                            let v = self.value(elem, row, &p.name, item)?;
                            if let Some((items, _)) = list.as_mut().filter(|_| store) {
                                items.push(v);
                            }
                        }
                    }
                }
            }
        }
        Ok(Decoded { columns, list })
    }
}

fn int_range(kind: ScalarKind) -> (f64, f64) {
    match kind {
        ScalarKind::I8 => (i8::MIN as f64, i8::MAX as f64),
        ScalarKind::U8 => (0.0, u8::MAX as f64),
        ScalarKind::I16 => (i16::MIN as f64, i16::MAX as f64),
        ScalarKind::U16 => (0.0, u16::MAX as f64),
        ScalarKind::I32 => (i32::MIN as f64, i32::MAX as f64),
        ScalarKind::U32 => (0.0, u32::MAX as f64),
        ScalarKind::F32 | ScalarKind::F64 => (f64::NEG_INFINITY, f64::INFINITY),
    }
}

/// Decodes every element in order; keeps the ones for which `want(i)` gives `Some(list)`.
///
/// All elements are walked so that a body that is shorter or longer than the header
/// promises is reported, whatever element it concerns.
fn decode_body(
    path: &Path,
    bytes: &[u8],
    header: &Header,
    want: impl Fn(usize) -> Option<Option<usize>>,
) -> Result<(Vec<Option<Decoded>>, Vec<usize>)> {
    let body = bytes.get(header.body_offset..).unwrap_or(&[]);
    let mut out = Vec::with_capacity(header.elements.len());
    let mut starts = Vec::with_capacity(header.elements.len());
    match header.encoding {
        PlyEncoding::Ascii => {
            let mut c = AsciiBody {
                path,
                body,
                pos: 0,
                first_line: header.header_lines + 1,
            };
            for (i, e) in header.elements.iter().enumerate() {
                let w = want(i);
                let d = c.element(e, w.is_some(), w.flatten())?;
                out.push(w.map(|_| d));
            }
            if let Some((at, tok)) = c.next_token() {
                return Err(malformed(
                    path,
                    format!(
                        "line {}: unexpected `{}` after the last declared element: the header's \
                         element counts ({}) are smaller than the data",
                        c.line_of(at),
                        String::from_utf8_lossy(tok),
                        counts_text(header)
                    ),
                ));
            }
        }
        PlyEncoding::BinaryLittleEndian | PlyEncoding::BinaryBigEndian => {
            let mut c = BinBody {
                path,
                body,
                pos: 0,
                big: header.encoding == PlyEncoding::BinaryBigEndian,
                base: header.body_offset,
            };
            for (i, e) in header.elements.iter().enumerate() {
                let w = want(i);
                starts.push(c.pos);
                let d = c.element(e, w.is_some(), w.flatten())?;
                out.push(w.map(|_| d));
            }
            let extra = body.len() - c.pos;
            // A trailing line break or padding is common; a whole row more is a lying header.
            let slack = header
                .elements
                .last()
                .and_then(Element::fixed_stride)
                .unwrap_or(usize::MAX)
                .max(4);
            if extra >= slack
                && !body[c.pos..]
                    .iter()
                    .all(|b| b.is_ascii_whitespace() || *b == 0)
            {
                return Err(malformed(
                    path,
                    format!(
                        "{extra} bytes follow the last declared element at byte {}: the header's \
                         element counts ({}) are smaller than the data",
                        header.body_offset + c.pos,
                        counts_text(header)
                    ),
                ));
            }
        }
    }
    Ok((out, starts))
}

fn counts_text(header: &Header) -> String {
    header
        .elements
        .iter()
        .map(|e| format!("{} {}", e.name, e.count))
        .collect::<Vec<_>>()
        .join(", ")
}

// ---------------------------------------------------------------------------------------------
// Vertex properties → cloud attributes
// ---------------------------------------------------------------------------------------------

const LABEL_NAMES: [&str; 5] = [
    "label",
    "class",
    "classification",
    "scalar_classification",
    "scalar_label",
];
const INSTANCE_NAMES: [&str; 6] = [
    "instance",
    "instance_id",
    "scalar_instance",
    "scalar_instance_id",
    "segment",
    "segment_id",
];

/// Finds a property by (exact) name among the scalar ones.
fn find(elem: &Element, name: &str) -> Option<usize> {
    elem.properties
        .iter()
        .position(|p| p.name == name && matches!(p.ty, PropType::Scalar(_)))
}

fn scalar_kind(elem: &Element, i: usize) -> ScalarKind {
    match elem.properties[i].ty {
        PropType::Scalar(k) => k,
        PropType::List { item, .. } => item,
    }
}

fn find_triple(elem: &Element, sets: &[[&str; 3]]) -> Option<[usize; 3]> {
    sets.iter()
        .find_map(|s| Some([find(elem, s[0])?, find(elem, s[1])?, find(elem, s[2])?]))
}

fn integral_i32(x: f64) -> bool {
    x.fract() == 0.0 && x >= i32::MIN as f64 && x <= i32::MAX as f64
}

/// Vertex values still to be turned into attributes: decoded columns (ascii, rows with
/// lists), or raw fixed-size binary rows decoded on demand — each triple (positions, normals,
/// colours) in one parallel pass straight into its final `[f64; 3]` form.
enum VertexData<'a> {
    Columns(Vec<Vec<f64>>),
    Rows {
        rows: &'a [u8],
        n: usize,
        stride: usize,
        offs: Vec<usize>,
        kinds: Vec<ScalarKind>,
        big: bool,
    },
}

/// Rows per parallel work unit when decoding binary rows.
const ROW_CHUNK: usize = 1 << 15;

impl VertexData<'_> {
    fn rows_of<'b>(elem: &Element, rows: &'b [u8], big: bool) -> Option<VertexData<'b>> {
        let stride = elem.fixed_stride()?;
        let mut offs = Vec::with_capacity(elem.properties.len());
        let mut kinds = Vec::with_capacity(elem.properties.len());
        let mut o = 0;
        for p in &elem.properties {
            let PropType::Scalar(k) = p.ty else {
                return None;
            };
            offs.push(o);
            kinds.push(k);
            o += kind_size(k);
        }
        let n = elem.count;
        let rows = rows.get(..n.checked_mul(stride)?)?;
        Some(VertexData::Rows {
            rows,
            n,
            stride,
            offs,
            kinds,
            big,
        })
    }

    /// Takes column `i` out (a list property gives an empty column).
    fn column(&mut self, i: usize) -> Vec<f64> {
        match self {
            VertexData::Columns(c) => std::mem::take(&mut c[i]),
            VertexData::Rows {
                rows,
                n,
                stride,
                offs,
                kinds,
                big,
            } => decode_column(rows, *n, *stride, offs[i], kinds[i], *big),
        }
    }

    /// True when every value of column `i` satisfies `pred`.
    fn all(&self, i: usize, pred: impl Fn(f64) -> bool + Sync) -> bool {
        match self {
            VertexData::Columns(c) => c[i].iter().all(|&v| pred(v)),
            VertexData::Rows {
                rows,
                stride,
                offs,
                kinds,
                big,
                ..
            } => rows.par_chunks(ROW_CHUNK * *stride).all(|ch| {
                ch.chunks_exact(*stride)
                    .all(|r| pred(read_bin(r, offs[i], kinds[i], *big).unwrap_or(f64::NAN)))
            }),
        }
    }

    /// Columns `idx` as rows of three; with `u8_colors` each value v becomes
    /// `color_from_u8(v)` (the exact same f64 the rest of Pomona uses).
    fn triple(&mut self, idx: [usize; 3], u8_colors: bool) -> Vec<[f64; 3]> {
        let lut: [f64; 256] = std::array::from_fn(|i| color_from_u8(i as u8));
        let map = |v: f64| if u8_colors { lut[v as u8 as usize] } else { v };
        match self {
            VertexData::Columns(_) => {
                let [a, b, c] = idx.map(|i| self.column(i));
                a.into_iter()
                    .zip(b)
                    .zip(c)
                    .map(|((a, b), c)| [map(a), map(b), map(c)])
                    .collect()
            }
            VertexData::Rows {
                rows,
                n,
                stride,
                offs,
                kinds,
                big,
            } => {
                let (o, k, big, stride) =
                    (idx.map(|i| offs[i]), idx.map(|i| kinds[i]), *big, *stride);
                let mut out = vec![[0.0f64; 3]; *n];
                // Specialised loops for the common same-type triples; generic otherwise.
                macro_rules! fill {
                    ($t:ty, $sz:expr) => {
                        out.par_chunks_mut(ROW_CHUNK)
                            .zip(rows.par_chunks(ROW_CHUNK * stride))
                            .for_each(|(dst, src)| {
                                for (d, r) in dst.iter_mut().zip(src.chunks_exact(stride)) {
                                    for a in 0..3 {
                                        let mut b = [0u8; $sz];
                                        b.copy_from_slice(&r[o[a]..o[a] + $sz]);
                                        let v = if big {
                                            <$t>::from_be_bytes(b)
                                        } else {
                                            <$t>::from_le_bytes(b)
                                        };
                                        d[a] = map(v as f64);
                                    }
                                }
                            })
                    };
                }
                let same = k[1] == k[0] && k[2] == k[0];
                match k[0] {
                    ScalarKind::F32 if same => fill!(f32, 4),
                    ScalarKind::F64 if same => fill!(f64, 8),
                    ScalarKind::U8 if same => fill!(u8, 1),
                    _ => out
                        .par_chunks_mut(ROW_CHUNK)
                        .zip(rows.par_chunks(ROW_CHUNK * stride))
                        .for_each(|(dst, src)| {
                            for (d, r) in dst.iter_mut().zip(src.chunks_exact(stride)) {
                                for a in 0..3 {
                                    d[a] = map(read_bin(r, o[a], k[a], big).unwrap_or(f64::NAN));
                                }
                            }
                        }),
                }
                out
            }
        }
    }
}

/// Builds a cloud from the vertex values.
fn cloud_from_vertices(
    path: &Path,
    elem: &Element,
    mut data: VertexData<'_>,
) -> Result<PointCloud> {
    let n = elem.count;
    let Some([ix, iy, iz]) = find_triple(elem, &[["x", "y", "z"]]) else {
        return Err(Error::Unsupported {
            path: path.to_path_buf(),
            format: FMT,
            detail: format!("element {} has no scalar x, y and z properties", elem.name),
        });
    };
    let mut used = vec![false; elem.properties.len()];
    // One storage type for all three axes: theirs when they agree, else double (lossless).
    let kinds = [ix, iy, iz].map(|i| scalar_kind(elem, i));
    let position_kind = if kinds.iter().all(|&k| k == kinds[0]) {
        kinds[0]
    } else {
        ScalarKind::F64
    };
    let mut cloud = PointCloud {
        position_kind: Some(position_kind),
        ..Default::default()
    };
    cloud.positions = data.triple([ix, iy, iz], false);
    used[ix] = true;
    used[iy] = true;
    used[iz] = true;

    if let Some([a, b, c]) = find_triple(
        elem,
        &[["nx", "ny", "nz"], ["normal_x", "normal_y", "normal_z"]],
    ) {
        cloud.normals = Some(data.triple([a, b, c], false));
        for i in [a, b, c] {
            used[i] = true;
        }
    }

    if let Some(rgb) = find_triple(
        elem,
        &[
            ["red", "green", "blue"],
            ["r", "g", "b"],
            ["diffuse_red", "diffuse_green", "diffuse_blue"],
        ],
    ) {
        let kinds = rgb.map(|i| scalar_kind(elem, i));
        let same = kinds[1] == kinds[0] && kinds[2] == kinds[0];
        let unit = |v: f64| (0.0..=1.0).contains(&v);
        let take = match kinds[0] {
            ScalarKind::U8 if same => Some(false),
            ScalarKind::F32 | ScalarKind::F64 if same && rgb.iter().all(|&i| data.all(i, unit)) => {
                Some(true)
            }
            _ => None, // other colour encodings stay as plain fields, unchanged
        };
        if let Some(float) = take {
            // u8 values become exactly color_from_u8(v).
            cloud.colors = Some(data.triple(rgb, !float));
            cloud.float_colors = float;
            for i in rgb {
                used[i] = true;
            }
        }
    }
    if let Some(i) = find(elem, "curvature") {
        cloud.curvature = Some(data.column(i));
        used[i] = true;
    }
    let pick = |names: &[&str], used: &[bool], data: &VertexData<'_>| {
        elem.properties.iter().enumerate().position(|(i, p)| {
            !used[i]
                && matches!(p.ty, PropType::Scalar(_))
                && names.contains(&p.name.to_ascii_lowercase().as_str())
                && data.all(i, integral_i32)
        })
    };
    if let Some(i) = pick(&LABEL_NAMES, &used, &data) {
        cloud.labels = Some(data.column(i).into_iter().map(|v| v as i32).collect());
        used[i] = true;
    }
    if let Some(i) = pick(&INSTANCE_NAMES, &used, &data) {
        cloud.instances = Some(data.column(i).into_iter().map(|v| v as i32).collect());
        used[i] = true;
    }
    for (i, p) in elem.properties.iter().enumerate() {
        if let PropType::Scalar(kind) = p.ty
            && !used[i]
        {
            cloud.fields.push(ScalarField {
                name: p.name.clone(),
                kind,
                values: data.column(i),
            });
        }
    }
    debug_assert_eq!(cloud.positions.len(), n);
    Ok(cloud)
}

/// Parses a PLY point cloud held in memory: the vertex element; other elements are skipped.
pub fn read_cloud(path: &Path, bytes: &[u8], opts: &ReadOptions) -> Result<PointCloud> {
    let header = parse_header(path, bytes)?;
    let Some(vi) = header.vertex_element() else {
        return Err(Error::Unsupported {
            path: path.to_path_buf(),
            format: FMT,
            detail: "no vertex element (and no element with x, y, z)".into(),
        });
    };
    if header.elements[vi].count == 0 {
        return Err(Error::Empty {
            path: path.to_path_buf(),
            detail: format!("element {} declares 0 rows", header.elements[vi].name),
        });
    }
    let elem = &header.elements[vi];
    let binary = header.encoding != PlyEncoding::Ascii;
    let fast = binary && elem.fixed_stride().is_some();
    // Fixed-size binary rows are only walked here and decoded straight from the bytes below.
    let (mut decoded, starts) =
        decode_body(path, bytes, &header, |i| (i == vi && !fast).then_some(None))?;
    let body = bytes.get(header.body_offset..).unwrap_or(&[]);
    let rows = starts.get(vi).and_then(|&s| body.get(s..)).and_then(|r| {
        VertexData::rows_of(elem, r, header.encoding == PlyEncoding::BinaryBigEndian)
    });
    let data = match rows {
        Some(rows) if fast => rows,
        _ => VertexData::Columns(
            decoded
                .get_mut(vi)
                .and_then(Option::take)
                .map(|d| d.columns)
                .unwrap_or_default(),
        ),
    };
    let cloud = cloud_from_vertices(path, elem, data)?;
    apply_nan_policy(path, cloud, opts.nan)
}

/// Parses a PLY triangle mesh held in memory (polygons are fan-triangulated).
pub fn read_mesh(path: &Path, bytes: &[u8]) -> Result<TriangleMesh> {
    let header = parse_header(path, bytes)?;
    let Some(vi) = header.vertex_element() else {
        return Err(Error::Unsupported {
            path: path.to_path_buf(),
            format: FMT,
            detail: "no vertex element".into(),
        });
    };
    let fi = header.elements.iter().position(|e| e.name == "face");
    let face_list = fi.and_then(|fi| {
        let props = &header.elements[fi].properties;
        props
            .iter()
            .position(|p| {
                matches!(p.ty, PropType::List { .. })
                    && (p.name == "vertex_indices" || p.name == "vertex_index")
            })
            .or_else(|| {
                props
                    .iter()
                    .position(|p| matches!(p.ty, PropType::List { .. }))
            })
    });
    let (mut decoded, _) = decode_body(path, bytes, &header, |i| {
        if i == vi {
            Some(None)
        } else if Some(i) == fi {
            Some(face_list)
        } else {
            None
        }
    })?;
    let vcols = decoded
        .get_mut(vi)
        .and_then(Option::take)
        .map(|d| d.columns)
        .unwrap_or_default();
    let cloud = cloud_from_vertices(path, &header.elements[vi], VertexData::Columns(vcols))?;
    let nv = cloud.positions.len();
    let mut faces = Vec::new();
    if let Some(fi) = fi
        && let Some(Decoded {
            list: Some((items, spans)),
            ..
        }) = decoded.get_mut(fi).and_then(Option::take)
    {
        faces.reserve(spans.len());
        for (row, &(start, len)) in spans.iter().enumerate() {
            let idx = &items[start..start + len];
            let mut ids = Vec::with_capacity(len);
            for &v in idx {
                if !(v >= 0.0 && v.fract() == 0.0 && (v as usize) < nv) {
                    return Err(malformed(
                        path,
                        format!("face {row} refers to vertex {v}, but there are {nv} vertices"),
                    ));
                }
                ids.push(v as u32);
            }
            for k in 1..ids.len().saturating_sub(1) {
                faces.push([ids[0], ids[k], ids[k + 1]]);
            }
        }
    }
    let colors = cloud.colors;
    Ok(TriangleMesh {
        vertices: cloud.positions,
        faces,
        vertex_normals: cloud.normals,
        vertex_colors: colors,
    })
}

// ---------------------------------------------------------------------------------------------
// Writing
// ---------------------------------------------------------------------------------------------

/// Where an output property takes its values from.
enum Src<'a> {
    Pos(usize),
    Normal(usize),
    Color(usize),
    Curvature,
    Label,
    Instance,
    Field(&'a ScalarField),
    MeshPos(usize),
    MeshNormal(usize),
    MeshColor(usize),
}

struct OutProp<'a> {
    name: String,
    kind: ScalarKind,
    src: Src<'a>,
}

/// Appends the three per-axis properties `names` (x/y/z, nx/ny/nz, red/green/blue) of one kind.
fn push_triple<'a>(
    props: &mut Vec<OutProp<'a>>,
    names: [&str; 3],
    kind: ScalarKind,
    src: fn(usize) -> Src<'a>,
) {
    for (a, n) in names.into_iter().enumerate() {
        props.push(OutProp {
            name: n.into(),
            kind,
            src: src(a),
        });
    }
}

/// F32 when every value survives a round trip through f32 (NaN included), else F64.
fn float_kind<'a>(mut values: impl Iterator<Item = &'a f64>) -> ScalarKind {
    if values.all(|&v| v.is_nan() || f64::from(v as f32) == v) {
        ScalarKind::F32
    } else {
        ScalarKind::F64
    }
}

fn cloud_props(cloud: &PointCloud) -> Vec<OutProp<'_>> {
    let mut props = Vec::new();
    let pk = cloud.position_kind.unwrap_or(ScalarKind::F32);
    push_triple(&mut props, ["x", "y", "z"], pk, Src::Pos);
    if let Some(nr) = &cloud.normals {
        let k = float_kind(nr.iter().flatten());
        push_triple(&mut props, ["nx", "ny", "nz"], k, Src::Normal);
    }
    if let Some(c) = &cloud.colors {
        let k = if cloud.float_colors {
            float_kind(c.iter().flatten())
        } else {
            ScalarKind::U8
        };
        push_triple(&mut props, ["red", "green", "blue"], k, Src::Color);
    }
    if let Some(c) = &cloud.curvature {
        props.push(OutProp {
            name: "curvature".into(),
            kind: float_kind(c.iter()),
            src: Src::Curvature,
        });
    }
    if cloud.labels.is_some() {
        props.push(OutProp {
            name: "label".into(),
            kind: ScalarKind::I32,
            src: Src::Label,
        });
    }
    if cloud.instances.is_some() {
        props.push(OutProp {
            name: "instance".into(),
            kind: ScalarKind::I32,
            src: Src::Instance,
        });
    }
    for f in &cloud.fields {
        props.push(OutProp {
            name: sanitize_name(&f.name),
            kind: f.kind,
            src: Src::Field(f),
        });
    }
    props
}

/// PLY names are single tokens: replace anything else by `_`.
fn sanitize_name(name: &str) -> String {
    let s: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect();
    if s.chars()
        .next()
        .is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
    {
        s
    } else {
        format!("_{s}")
    }
}

fn value_cloud(cloud: &PointCloud, src: &Src<'_>, i: usize) -> f64 {
    match *src {
        Src::Pos(a) => cloud.positions[i][a],
        Src::Normal(a) => cloud.normals.as_ref().map_or(0.0, |v| v[i][a]),
        Src::Color(a) => cloud.colors.as_ref().map_or(0.0, |v| {
            if cloud.float_colors {
                v[i][a]
            } else {
                f64::from(color_to_u8(v[i][a]))
            }
        }),
        Src::Curvature => cloud.curvature.as_ref().map_or(0.0, |v| v[i]),
        Src::Label => cloud.labels.as_ref().map_or(0.0, |v| f64::from(v[i])),
        Src::Instance => cloud.instances.as_ref().map_or(0.0, |v| f64::from(v[i])),
        Src::Field(f) => f.values[i],
        _ => 0.0,
    }
}

fn value_mesh(mesh: &TriangleMesh, src: &Src<'_>, i: usize) -> f64 {
    match *src {
        Src::MeshPos(a) => mesh.vertices[i][a],
        Src::MeshNormal(a) => mesh.vertex_normals.as_ref().map_or(0.0, |v| v[i][a]),
        Src::MeshColor(a) => mesh
            .vertex_colors
            .as_ref()
            .map_or(0.0, |v| f64::from(color_to_u8(v[i][a]))),
        _ => 0.0,
    }
}

/// Appends `v` stored as `kind` (integers saturate; NaN becomes 0 for integer kinds).
#[inline]
fn put_bin(buf: &mut Vec<u8>, kind: ScalarKind, v: f64, big: bool) {
    macro_rules! put {
        ($x:expr) => {{
            let x = $x;
            if big {
                buf.extend_from_slice(&x.to_be_bytes())
            } else {
                buf.extend_from_slice(&x.to_le_bytes())
            }
        }};
    }
    match kind {
        ScalarKind::I8 => put!(v as i8),
        ScalarKind::U8 => put!(v as u8),
        ScalarKind::I16 => put!(v as i16),
        ScalarKind::U16 => put!(v as u16),
        ScalarKind::I32 => put!(v as i32),
        ScalarKind::U32 => put!(v as u32),
        ScalarKind::F32 => put!(v as f32),
        ScalarKind::F64 => put!(v),
    }
}

fn put_ascii(buf: &mut Vec<u8>, kind: ScalarKind, v: f64) {
    use std::io::Write as _;
    let _ = match kind {
        ScalarKind::I8 => write!(buf, "{}", v as i8),
        ScalarKind::U8 => write!(buf, "{}", v as u8),
        ScalarKind::I16 => write!(buf, "{}", v as i16),
        ScalarKind::U16 => write!(buf, "{}", v as u16),
        ScalarKind::I32 => write!(buf, "{}", v as i32),
        ScalarKind::U32 => write!(buf, "{}", v as u32),
        ScalarKind::F32 => write!(buf, "{}", v as f32),
        ScalarKind::F64 => write!(buf, "{v}"),
    };
}

fn write_header(
    out: &mut Vec<u8>,
    encoding: PlyEncoding,
    n: usize,
    props: &[OutProp<'_>],
    faces: Option<usize>,
) {
    use std::io::Write as _;
    let _ = writeln!(
        out,
        "ply\nformat {} 1.0\ncomment written by pomona",
        encoding.keyword()
    );
    let _ = writeln!(out, "element vertex {n}");
    for p in props {
        let _ = writeln!(out, "property {} {}", kind_name(p.kind), p.name);
    }
    if let Some(f) = faces {
        let _ = writeln!(
            out,
            "element face {f}\nproperty list uchar int vertex_indices"
        );
    }
    let _ = writeln!(out, "end_header");
}

/// Streams the vertex rows (and faces) in `encoding`, flushing in chunks.
fn write_rows(
    path: &Path,
    w: &mut dyn Write,
    encoding: PlyEncoding,
    n: usize,
    props: &[OutProp<'_>],
    value: impl Fn(&Src<'_>, usize) -> f64,
    faces: &[[u32; 3]],
) -> Result<()> {
    let big = encoding == PlyEncoding::BinaryBigEndian;
    let mut buf: Vec<u8> = Vec::with_capacity(1 << 20);
    for i in 0..n {
        for (j, p) in props.iter().enumerate() {
            let v = value(&p.src, i);
            if encoding == PlyEncoding::Ascii {
                if j > 0 {
                    buf.push(b' ');
                }
                put_ascii(&mut buf, p.kind, v);
            } else {
                put_bin(&mut buf, p.kind, v, big);
            }
        }
        if encoding == PlyEncoding::Ascii {
            buf.push(b'\n');
        }
        if buf.len() > (1 << 20) - 4096 {
            w.write_all(&buf).map_err(wio(path))?;
            buf.clear();
        }
    }
    for f in faces {
        if encoding == PlyEncoding::Ascii {
            use std::io::Write as _;
            let _ = writeln!(buf, "3 {} {} {}", f[0], f[1], f[2]);
        } else {
            buf.push(3);
            for &v in f {
                put_bin(&mut buf, ScalarKind::I32, f64::from(v), big);
            }
        }
        if buf.len() > (1 << 20) - 4096 {
            w.write_all(&buf).map_err(wio(path))?;
            buf.clear();
        }
    }
    w.write_all(&buf).map_err(wio(path))
}

/// Writes a cloud as PLY, keeping every attribute and field (see the module notes for types).
pub fn write_cloud(
    path: &Path,
    w: &mut dyn Write,
    cloud: &PointCloud,
    encoding: PlyEncoding,
) -> Result<()> {
    let props = cloud_props(cloud);
    let mut head = Vec::new();
    write_header(&mut head, encoding, cloud.len(), &props, None);
    w.write_all(&head).map_err(wio(path))?;
    write_rows(
        path,
        w,
        encoding,
        cloud.len(),
        &props,
        |s, i| value_cloud(cloud, s, i),
        &[],
    )
}

/// Writes a triangle mesh as PLY: vertex x y z [nx ny nz] [red green blue], then
/// `list uchar int vertex_indices` faces. Coordinates are float when exact in f32, else double.
pub fn write_mesh(
    path: &Path,
    w: &mut dyn Write,
    mesh: &TriangleMesh,
    encoding: PlyEncoding,
) -> Result<()> {
    let mut props = Vec::new();
    let pk = float_kind(mesh.vertices.iter().flatten());
    push_triple(&mut props, ["x", "y", "z"], pk, Src::MeshPos);
    if let Some(nr) = &mesh.vertex_normals {
        let k = float_kind(nr.iter().flatten());
        push_triple(&mut props, ["nx", "ny", "nz"], k, Src::MeshNormal);
    }
    if mesh.vertex_colors.is_some() {
        push_triple(
            &mut props,
            ["red", "green", "blue"],
            ScalarKind::U8,
            Src::MeshColor,
        );
    }
    let mut head = Vec::new();
    write_header(
        &mut head,
        encoding,
        mesh.vertices.len(),
        &props,
        Some(mesh.faces.len()),
    );
    w.write_all(&head).map_err(wio(path))?;
    write_rows(
        path,
        w,
        encoding,
        mesh.vertices.len(),
        &props,
        |s, i| value_mesh(mesh, s, i),
        &mesh.faces,
    )
}

#[cfg(test)]
mod tests {
    //! Every scalar type and alias in every encoding, colour/label/instance name variants, and
    //! list properties, against hand-encoded bodies (independent of the writer).
    use super::*;

    const TYPES: [(&str, ScalarKind, f64, f64); 16] = [
        ("char", ScalarKind::I8, -128.0, 127.0),
        ("int8", ScalarKind::I8, -5.0, 7.0),
        ("uchar", ScalarKind::U8, 0.0, 255.0),
        ("uint8", ScalarKind::U8, 1.0, 200.0),
        ("short", ScalarKind::I16, -32768.0, 32767.0),
        ("int16", ScalarKind::I16, -3.0, 3.0),
        ("ushort", ScalarKind::U16, 0.0, 65535.0),
        ("uint16", ScalarKind::U16, 9.0, 10.0),
        ("int", ScalarKind::I32, -2147483648.0, 2147483647.0),
        ("int32", ScalarKind::I32, -1.0, 1.0),
        ("uint", ScalarKind::U32, 0.0, 4294967295.0),
        ("uint32", ScalarKind::U32, 5.0, 6.0),
        ("float", ScalarKind::F32, -1.5, 0.1f32 as f64),
        ("float32", ScalarKind::F32, 2.25, 1e-30f32 as f64),
        ("double", ScalarKind::F64, 0.1, -1e300),
        ("float64", ScalarKind::F64, std::f64::consts::PI, 2.5),
    ];

    fn encode(kind: ScalarKind, v: f64, big: bool, out: &mut Vec<u8>) {
        put_bin(out, kind, v, big);
    }

    fn file(encoding: &str) -> Vec<u8> {
        let mut h = format!("ply\nformat {encoding} 1.0\ncomment all types\nobj_info test\n");
        h.push_str("element vertex 2\nproperty float x\nproperty float y\nproperty double z\n");
        for (i, (t, ..)) in TYPES.iter().enumerate() {
            h.push_str(&format!("property {t} p{i}\n"));
        }
        h.push_str("property float diffuse_red\nproperty float diffuse_green\n");
        h.push_str("property float diffuse_blue\nproperty float class\n");
        h.push_str("property ushort scalar_instance\nproperty float scalar_Classification\n");
        h.push_str("element face 1\nproperty list uchar uint vertex_indices\n");
        h.push_str("property float quality\nend_header\n");
        let mut b = h.into_bytes();
        let rows: [[f64; 3]; 2] = [[1.0, 2.0, 0.1], [-0.5, 1e-3f32 as f64, 7.0]];
        let tail: [[f64; 6]; 2] = [
            [0.0, 0.5, 1.0, 2.0, 9.0, 0.5],
            [1.0, 0.25, 0.0, 0.0, 65535.0, 1.0],
        ];
        let big = encoding == "binary_big_endian";
        for r in 0..2 {
            let mut vals: Vec<(ScalarKind, f64)> = vec![
                (ScalarKind::F32, rows[r][0]),
                (ScalarKind::F32, rows[r][1]),
                (ScalarKind::F64, rows[r][2]),
            ];
            for (_, k, lo, hi) in TYPES {
                vals.push((k, if r == 0 { lo } else { hi }));
            }
            vals.push((ScalarKind::F32, tail[r][0]));
            vals.push((ScalarKind::F32, tail[r][1]));
            vals.push((ScalarKind::F32, tail[r][2]));
            vals.push((ScalarKind::F32, tail[r][3]));
            vals.push((ScalarKind::U16, tail[r][4]));
            vals.push((ScalarKind::F32, tail[r][5]));
            if encoding == "ascii" {
                let t: Vec<String> = vals
                    .iter()
                    .map(|&(k, v)| match k {
                        ScalarKind::F32 => format!("{}", v as f32),
                        ScalarKind::F64 => format!("{v:e}"),
                        _ => format!("{v}"),
                    })
                    .collect();
                b.extend_from_slice(t.join(" ").as_bytes());
                b.extend_from_slice(if r == 0 { b"\r\n" } else { b"\n" });
            } else {
                for (k, v) in vals {
                    encode(k, v, big, &mut b);
                }
            }
        }
        if encoding == "ascii" {
            b.extend_from_slice(b"4 0 1 1 0 0.5\n");
        } else {
            b.push(4);
            for v in [0.0, 1.0, 1.0, 0.0] {
                encode(ScalarKind::U32, v, big, &mut b);
            }
            encode(ScalarKind::F32, 0.5, big, &mut b);
        }
        b
    }

    #[test]
    fn every_type_alias_and_encoding_decodes_exactly() {
        let path = Path::new("types.ply");
        for enc in ["ascii", "binary_little_endian", "binary_big_endian"] {
            let bytes = file(enc);
            let c = read_cloud(path, &bytes, &ReadOptions::default())
                .unwrap_or_else(|e| panic!("{enc}: {e}"));
            assert_eq!(c.len(), 2, "{enc}");
            assert_eq!(
                c.position_kind,
                Some(ScalarKind::F64),
                "{enc}: float x, y with double z"
            );
            assert_eq!(c.positions[0], [1.0, 2.0, 0.1], "{enc}");
            assert_eq!(c.positions[1], [-0.5, 1e-3f32 as f64, 7.0], "{enc}");
            for (i, (t, k, lo, hi)) in TYPES.iter().enumerate() {
                let f = c
                    .field(&format!("p{i}"))
                    .unwrap_or_else(|| panic!("{enc} {t}"));
                assert_eq!(f.kind, *k, "{enc} {t}");
                assert_eq!(f.values, vec![*lo, *hi], "{enc} {t}");
            }
            assert!(c.float_colors, "{enc}");
            assert_eq!(
                c.colors.as_deref(),
                Some(&[[0.0, 0.5, 1.0], [1.0, 0.25, 0.0]][..]),
                "{enc}"
            );
            assert_eq!(
                c.labels.as_deref(),
                Some(&[2, 0][..]),
                "{enc}: class → labels"
            );
            assert_eq!(c.instances.as_deref(), Some(&[9, 65535][..]), "{enc}");
            // Non-integral classification values stay a field, unchanged.
            let sc = c.field("scalar_Classification").expect("kept as field");
            assert_eq!(sc.values, vec![0.5, 1.0], "{enc}");
            assert_eq!(
                c.fields.len(),
                17,
                "{enc}: 16 typed fields + scalar_Classification"
            );

            let m = read_mesh(path, &bytes).unwrap();
            assert_eq!(m.faces, vec![[0, 1, 1], [0, 1, 0]], "{enc}: quad fan");
        }
    }

    #[test]
    fn writer_round_trips_every_type_in_every_encoding() {
        let path = Path::new("types.ply");
        let src = read_cloud(path, &file("binary_little_endian"), &ReadOptions::default()).unwrap();
        for enc in [
            PlyEncoding::Ascii,
            PlyEncoding::BinaryLittleEndian,
            PlyEncoding::BinaryBigEndian,
        ] {
            let mut out = Vec::new();
            write_cloud(path, &mut out, &src, enc).unwrap();
            let back = read_cloud(path, &out, &ReadOptions::default()).unwrap();
            assert_eq!(back, src, "{enc:?}");
        }
    }

    #[test]
    fn u8_colours_under_any_of_the_three_naming_schemes() {
        for names in [
            ["red", "green", "blue"],
            ["r", "g", "b"],
            ["diffuse_red", "diffuse_green", "diffuse_blue"],
        ] {
            let text = format!(
                "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n\
                 property float z\nproperty uchar {}\nproperty uchar {}\nproperty uchar {}\n\
                 property uchar alpha\nend_header\n0 0 0 255 128 0 77\n",
                names[0], names[1], names[2]
            );
            let c =
                read_cloud(Path::new("c.ply"), text.as_bytes(), &ReadOptions::default()).unwrap();
            assert!(!c.float_colors);
            assert_eq!(
                c.colors.as_deref(),
                Some(&[[1.0, 128.0 / 255.0, 0.0]][..]),
                "{names:?}"
            );
            assert_eq!(c.field("alpha").map(|f| f.values.clone()), Some(vec![77.0]));
        }
    }
}

#[cfg(test)]
mod header_tests {
    //! Headers ply-rs-bw 4.0.1 refuses (each case was checked against it) are read by the
    //! lenient parser; properties declared twice are kept apart instead of merged.
    use super::*;

    fn cloud(bytes: &[u8]) -> PointCloud {
        read_cloud(Path::new("h.ply"), bytes, &ReadOptions::default())
            .unwrap_or_else(|e| panic!("{e}"))
    }

    #[test]
    fn headers_ply_rs_bw_refuses_are_read() {
        let body = "end_header\n1 2 3\n";
        let cases: [(&str, Vec<u8>); 5] = [
            ("latin-1 comment", {
                let mut v = b"ply\nformat ascii 1.0\ncomment caf\xe9\n".to_vec();
                v.extend_from_slice(b"element vertex 1\nproperty float x\nproperty float y\n");
                v.extend_from_slice(b"property float z\n");
                v.extend_from_slice(body.as_bytes());
                v
            }),
            (
                "blank and indented lines",
                format!(
                    "ply\nformat ascii 1.0\n\n  element vertex 1\nproperty float x\n\
                     property float y\n property float z\n{body}"
                )
                .into_bytes(),
            ),
            (
                "version without minor",
                format!(
                    "ply\nformat ascii 1\nelement vertex 1\nproperty float x\nproperty float y\n\
                     property float z\n{body}"
                )
                .into_bytes(),
            ),
            (
                "upper-case types",
                format!(
                    "ply\nformat ascii 1.0\nelement vertex 1\nproperty FLOAT x\nproperty Float y\n\
                     property float z\n{body}"
                )
                .into_bytes(),
            ),
            (
                "dotted name",
                "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n\
                 property float z\nproperty uchar my.value\nend_header\n1 2 3 9\n"
                    .as_bytes()
                    .to_vec(),
            ),
        ];
        assert!(
            parse_header_ply_rs(&cases[0].1).is_none(),
            "ply-rs-bw refuses latin-1"
        );
        for (name, bytes) in cases {
            let c = cloud(&bytes);
            assert_eq!(c.positions, vec![[1.0, 2.0, 3.0]], "{name}");
        }
    }

    #[test]
    fn a_property_declared_twice_keeps_both_columns() {
        let text = "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n\
                    property float z\nproperty float q\nproperty float q\nend_header\n1 2 3 4 5\n";
        assert!(
            parse_header_ply_rs(text.as_bytes()).is_none(),
            "ply-rs-bw merges them"
        );
        let c = cloud(text.as_bytes());
        let q: Vec<f64> = c.fields.iter().map(|f| f.values[0]).collect();
        assert_eq!(q, vec![4.0, 5.0]);
    }
}
