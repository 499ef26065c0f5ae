//! Text point clouds (`.xyz`, `.txt`, `.csv`, `.pts`): one point per line.
//!
//! Values are separated by whitespace or by commas (decided by the first data line). Lines
//! before the first numeric line are header lines (`//X,Y,Z,R,G,B`, `x y z label`, a PTS point
//! count, …); `#` and `//` comment lines are skipped anywhere. Every data line must have the
//! same number of values.
//!
//! Columns are named by the last header line when it has one name per column and names x, y
//! and z (case-insensitive; `r g b`/`red green blue`, `nx ny nz`, `label`/`class`/
//! `classification`, `instance`, `curvature` are recognised, anything else is kept as a field
//! under its name). Without such a header the column count decides, as the issue asks for
//! `x y z [r g b] [label]` and as the real data uses it (TrackPlant3D and the corn
//! `*_labeled.txt` files are `x y z id`, the corn `*_edited.txt` files `x y z r g b`):
//!
//! | columns | meaning |
//! | --- | --- |
//! | 3 | x y z |
//! | 4 | x y z label — when column 4 holds integers; otherwise a field `col_3` |
//! | 6 | x y z r g b — integers 0–255, or floats in [0, 1] (`float_colors`) |
//! | 7 | x y z r g b label |
//! | other | x y z, then fields `col_3`, `col_4`, … |
//!
//! A column that fails its rule (colours out of range, a non-integral label) is kept as a
//! field `col_N` rather than guessed at. Positions are parsed as f64 (`position_kind = F64`).
//!
//! The writer puts a `//x y z …` header line first whenever the cloud has more than positions,
//! so that the reader maps every column back exactly; floats are written with the shortest
//! text that reads back to the same f64 (or f32 when `position_kind` is F32) and always with a
//! decimal point, so float colours are never mistaken for 0–255 integers.

use crate::cloud::{PointCloud, ScalarField, ScalarKind, color_from_u8, color_to_u8};
use crate::error::{Error, Result};
use crate::io::{ReadOptions, apply_nan_policy, wio};
use rayon::prelude::*;
use std::io::Write;
use std::path::Path;

const FMT: &str = "XYZ";

fn malformed(path: &Path, detail: impl Into<String>) -> Error {
    Error::Malformed {
        path: path.to_path_buf(),
        format: FMT,
        detail: detail.into(),
    }
}

fn is_comment(l: &str) -> bool {
    l.starts_with('#') || l.starts_with("//") || l.starts_with('%')
}

fn split<'a>(line: &'a str, comma: bool) -> impl Iterator<Item = &'a str> + 'a {
    let sep: &[char] = if comma {
        &[',', ';']
    } else {
        &[' ', '\t', ',']
    };
    line.split(sep).map(str::trim).filter(|t| !t.is_empty())
}

fn is_int_token(t: &str) -> bool {
    let d = t.strip_prefix(['-', '+']).unwrap_or(t);
    !d.is_empty() && d.bytes().all(|b| b.is_ascii_digit())
}

/// What a column becomes.
#[derive(Debug, Clone, PartialEq)]
enum Role {
    Pos(usize),
    Normal(usize),
    Color(usize),
    Curvature,
    Label,
    Instance,
    Field(String),
}

fn role_of_name(name: &str) -> Role {
    match name.to_ascii_lowercase().as_str() {
        "x" => Role::Pos(0),
        "y" => Role::Pos(1),
        "z" => Role::Pos(2),
        "nx" | "normal_x" => Role::Normal(0),
        "ny" | "normal_y" => Role::Normal(1),
        "nz" | "normal_z" => Role::Normal(2),
        "r" | "red" => Role::Color(0),
        "g" | "green" => Role::Color(1),
        "b" | "blue" => Role::Color(2),
        "curvature" => Role::Curvature,
        "label" | "class" | "classification" | "scalar_classification" => Role::Label,
        "instance" | "instance_id" | "scalar_instance" => Role::Instance,
        _ => Role::Field(name.to_string()),
    }
}

fn col_name(i: usize) -> String {
    format!("col_{i}")
}

/// Parses a text point cloud held in memory.
pub fn read_cloud(path: &Path, bytes: &[u8], opts: &ReadOptions) -> Result<PointCloud> {
    let bytes = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes);
    let text = std::str::from_utf8(bytes).map_err(|e| {
        malformed(
            path,
            format!("not text: invalid UTF-8 at byte {}", e.valid_up_to()),
        )
    })?;

    // Classify lines: header lines until the first numeric line, then data lines.
    let mut header_line: Option<&str> = None;
    let mut data: Vec<(usize, &str)> = Vec::new();
    for (i, raw) in text.split('\n').enumerate() {
        let l = raw.trim();
        if l.is_empty() {
            continue;
        }
        let first = l
            .split([' ', '\t', ',', ';'])
            .find(|t| !t.is_empty())
            .unwrap_or("");
        let numeric = first.parse::<f64>().is_ok();
        if data.is_empty() {
            if numeric && !is_comment(l) {
                data.push((i + 1, l));
            } else {
                header_line = Some(l);
            }
        } else if is_comment(l) {
            continue;
        } else if numeric {
            data.push((i + 1, l));
        } else {
            return Err(malformed(
                path,
                format!("line {}: `{}` is not a row of numbers", i + 1, clip(l)),
            ));
        }
    }
    // A PTS file starts with its point count alone on a line.
    if data.len() >= 2
        && split(data[0].1, false).count() == 1
        && split(data[1].1, false).count() >= 3
    {
        data.remove(0);
    }
    let Some(&(first_line, first)) = data.first() else {
        return Err(Error::Empty {
            path: path.to_path_buf(),
            detail: "no numeric lines".into(),
        });
    };
    let comma = first.contains(',') || first.contains(';');
    let ncols = split(first, comma).count();
    if ncols < 3 {
        return Err(malformed(
            path,
            format!("line {first_line}: {ncols} values, need at least x y z"),
        ));
    }

    // Parse rows in parallel: row-major values and per-column "all integers" flags.
    let chunks: Vec<Result<(Vec<f64>, Vec<bool>)>> = data
        .par_chunks(8192)
        .map(|chunk| {
            let mut vals = Vec::with_capacity(chunk.len() * ncols);
            let mut ints = vec![true; ncols];
            for &(ln, l) in chunk {
                let mut k = 0;
                for t in split(l, comma) {
                    if k >= ncols {
                        k += 1;
                        continue;
                    }
                    let v = t.parse::<f64>().map_err(|_| {
                        malformed(path, format!("line {ln}: `{}` is not a number", clip(t)))
                    })?;
                    if ints[k] && !is_int_token(t) {
                        ints[k] = false;
                    }
                    vals.push(v);
                    k += 1;
                }
                if k != ncols {
                    return Err(malformed(
                        path,
                        format!("line {ln}: {k} values, but line {first_line} has {ncols}"),
                    ));
                }
            }
            Ok((vals, ints))
        })
        .collect();
    let n = data.len();
    let mut cols: Vec<Vec<f64>> = (0..ncols).map(|_| Vec::with_capacity(n)).collect();
    let mut ints = vec![true; ncols];
    for c in chunks {
        let (vals, ci) = c?;
        for row in vals.chunks_exact(ncols) {
            for (k, &v) in row.iter().enumerate() {
                cols[k].push(v);
            }
        }
        for (a, b) in ints.iter_mut().zip(ci) {
            *a &= b;
        }
    }

    let roles = assign_roles(header_line, ncols, &cols, &ints, comma);
    let cloud = build(path, roles, cols, &ints)?;
    apply_nan_policy(path, cloud, opts.nan)
}

fn clip(s: &str) -> String {
    if s.chars().count() > 40 {
        format!("{}…", s.chars().take(40).collect::<String>())
    } else {
        s.to_string()
    }
}

fn colour_ok(cols: &[Vec<f64>], ints: &[bool], idx: [usize; 3]) -> Option<bool> {
    let all_int = idx.iter().all(|&i| ints[i]);
    let in_u8 = idx
        .iter()
        .all(|&i| cols[i].iter().all(|v| (0.0..=255.0).contains(v)));
    let in_unit = idx
        .iter()
        .all(|&i| cols[i].iter().all(|v| (0.0..=1.0).contains(v)));
    if all_int && in_u8 {
        Some(false)
    } else if !all_int && in_unit {
        Some(true)
    } else {
        None
    }
}

fn label_ok(col: &[f64], int: bool) -> bool {
    int && col
        .iter()
        .all(|&v| v >= i32::MIN as f64 && v <= i32::MAX as f64)
}

/// Decides what every column is (see the module table).
fn assign_roles(
    header: Option<&str>,
    ncols: usize,
    cols: &[Vec<f64>],
    ints: &[bool],
    comma: bool,
) -> Vec<Role> {
    if let Some(h) = header {
        let h = h.trim_start_matches(['/', '#', '%']).trim();
        let names: Vec<&str> = split(h, comma)
            .flat_map(|t| t.split(','))
            .filter(|t| !t.is_empty())
            .collect();
        if names.len() == ncols {
            let roles: Vec<Role> = names.iter().map(|n| role_of_name(n)).collect();
            let has = |r: Role| roles.iter().filter(|&x| *x == r).count() == 1;
            if has(Role::Pos(0)) && has(Role::Pos(1)) && has(Role::Pos(2)) {
                return validate_roles(roles, &names, cols, ints);
            }
        }
    }
    let names: Vec<String> = (0..ncols).map(col_name).collect();
    let mut roles: Vec<Role> = (0..ncols)
        .map(|i| match i {
            0..=2 => Role::Pos(i),
            _ => Role::Field(col_name(i)),
        })
        .collect();
    match ncols {
        4 => roles[3] = Role::Label,
        6 => {
            roles[3] = Role::Color(0);
            roles[4] = Role::Color(1);
            roles[5] = Role::Color(2);
        }
        7 => {
            roles[3] = Role::Color(0);
            roles[4] = Role::Color(1);
            roles[5] = Role::Color(2);
            roles[6] = Role::Label;
        }
        _ => {}
    }
    let names: Vec<&str> = names.iter().map(String::as_str).collect();
    validate_roles(roles, &names, cols, ints)
}

/// Demotes to plain fields every role whose columns do not satisfy it.
fn validate_roles(
    mut roles: Vec<Role>,
    names: &[&str],
    cols: &[Vec<f64>],
    ints: &[bool],
) -> Vec<Role> {
    let find = |roles: &[Role], r: Role| -> Vec<usize> {
        roles
            .iter()
            .enumerate()
            .filter(|(_, x)| **x == r)
            .map(|(i, _)| i)
            .collect()
    };
    let demote = |roles: &mut Vec<Role>, i: usize| roles[i] = Role::Field(names[i].to_string());
    for group in [
        [Role::Color(0), Role::Color(1), Role::Color(2)],
        [Role::Normal(0), Role::Normal(1), Role::Normal(2)],
    ] {
        let idx: Vec<Vec<usize>> = group.iter().map(|r| find(&roles, r.clone())).collect();
        let complete = idx.iter().all(|v| v.len() == 1);
        let ok = complete
            && (group[0] != Role::Color(0)
                || colour_ok(cols, ints, [idx[0][0], idx[1][0], idx[2][0]]).is_some());
        if !ok {
            for i in idx.into_iter().flatten() {
                demote(&mut roles, i);
            }
        }
    }
    for r in [Role::Label, Role::Instance, Role::Curvature] {
        let idx = find(&roles, r.clone());
        for (k, &i) in idx.iter().enumerate() {
            let fine = k == 0 && (r == Role::Curvature || label_ok(&cols[i], ints[i]));
            if !fine {
                demote(&mut roles, i);
            }
        }
    }
    roles
}

fn build(
    path: &Path,
    roles: Vec<Role>,
    mut cols: Vec<Vec<f64>>,
    ints: &[bool],
) -> Result<PointCloud> {
    let at = |r: Role| roles.iter().position(|x| *x == r);
    let (Some(ix), Some(iy), Some(iz)) = (at(Role::Pos(0)), at(Role::Pos(1)), at(Role::Pos(2)))
    else {
        return Err(malformed(path, "no x, y and z columns"));
    };
    let zip3 = |c: &[Vec<f64>], a: usize, b: usize, d: usize| -> Vec<[f64; 3]> {
        c[a].iter()
            .zip(&c[b])
            .zip(&c[d])
            .map(|((&a, &b), &d)| [a, b, d])
            .collect()
    };
    let mut cloud = PointCloud {
        positions: zip3(&cols, ix, iy, iz),
        position_kind: Some(ScalarKind::F64),
        ..Default::default()
    };
    if let (Some(a), Some(b), Some(c)) = (
        at(Role::Normal(0)),
        at(Role::Normal(1)),
        at(Role::Normal(2)),
    ) {
        cloud.normals = Some(zip3(&cols, a, b, c));
    }
    if let (Some(a), Some(b), Some(c)) =
        (at(Role::Color(0)), at(Role::Color(1)), at(Role::Color(2)))
    {
        let float = !(ints[a] && ints[b] && ints[c]);
        let mut rgb = zip3(&cols, a, b, c);
        if !float {
            for p in rgb.iter_mut() {
                *p = p.map(|v| color_from_u8(v as u8));
            }
        }
        cloud.colors = Some(rgb);
        cloud.float_colors = float;
    }
    if let Some(i) = at(Role::Curvature) {
        cloud.curvature = Some(std::mem::take(&mut cols[i]));
    }
    if let Some(i) = at(Role::Label) {
        cloud.labels = Some(cols[i].iter().map(|&v| v as i32).collect());
    }
    if let Some(i) = at(Role::Instance) {
        cloud.instances = Some(cols[i].iter().map(|&v| v as i32).collect());
    }
    for (i, r) in roles.iter().enumerate() {
        if let Role::Field(name) = r {
            let kind = if label_ok(&cols[i], ints[i]) {
                ScalarKind::I32
            } else {
                ScalarKind::F64
            };
            cloud.fields.push(ScalarField {
                name: name.clone(),
                kind,
                values: std::mem::take(&mut cols[i]),
            });
        }
    }
    Ok(cloud)
}

/// Appends a float so that it reads back to the same value and always looks like a float.
fn put_float(buf: &mut Vec<u8>, v: f64, f32_digits: bool) {
    let start = buf.len();
    let _ = if f32_digits {
        write!(buf, "{}", v as f32)
    } else {
        write!(buf, "{v}")
    };
    if buf[start..]
        .iter()
        .all(|b| b.is_ascii_digit() || *b == b'-')
    {
        buf.extend_from_slice(b".0");
    }
}

fn put_int(buf: &mut Vec<u8>, v: f64) {
    let _ = write!(buf, "{}", v as i64);
}

/// Writes a cloud as text with separator `sep` (b' ' or b','), see the module notes.
pub fn write_cloud(path: &Path, w: &mut dyn Write, cloud: &PointCloud, sep: u8) -> Result<()> {
    let n = cloud.len();
    let s = sep as char;
    let mut names: Vec<String> = vec!["x".into(), "y".into(), "z".into()];
    if cloud.colors.is_some() {
        names.extend(["red", "green", "blue"].map(String::from));
    }
    if cloud.normals.is_some() {
        names.extend(["nx", "ny", "nz"].map(String::from));
    }
    if cloud.curvature.is_some() {
        names.push("curvature".into());
    }
    if cloud.labels.is_some() {
        names.push("label".into());
    }
    if cloud.instances.is_some() {
        names.push("instance".into());
    }
    for f in &cloud.fields {
        let clean: String = f
            .name
            .chars()
            .map(|c| {
                if c.is_whitespace() || c == ',' || c == ';' {
                    '_'
                } else {
                    c
                }
            })
            .collect();
        names.push(clean);
    }
    let mut buf: Vec<u8> = Vec::with_capacity(1 << 20);
    if names.len() > 3 {
        let _ = writeln!(buf, "//{}", names.join(&s.to_string()));
    }
    let f32_pos = cloud.position_kind == Some(ScalarKind::F32);
    // Columns whose every value is exact in f32 are printed with f32 digits (shorter, and what
    // the source stored); others with f64 digits.
    fn exact32(mut v: impl Iterator<Item = f64>) -> bool {
        v.all(|x| x.is_nan() || f64::from(x as f32) == x)
    }
    let f32_normals = cloud
        .normals
        .as_ref()
        .is_some_and(|n| exact32(n.iter().flatten().copied()));
    let f32_colors = cloud
        .colors
        .as_ref()
        .is_some_and(|n| exact32(n.iter().flatten().copied()));
    let f32_curv = cloud
        .curvature
        .as_ref()
        .is_some_and(|n| exact32(n.iter().copied()));
    for i in 0..n {
        let p = cloud.positions[i];
        for (a, v) in p.iter().enumerate() {
            if a > 0 {
                buf.push(sep);
            }
            put_float(&mut buf, *v, f32_pos);
        }
        if let Some(c) = &cloud.colors {
            for v in c[i] {
                buf.push(sep);
                if cloud.float_colors {
                    put_float(&mut buf, v, f32_colors);
                } else {
                    put_int(&mut buf, f64::from(color_to_u8(v)));
                }
            }
        }
        if let Some(nr) = &cloud.normals {
            for v in nr[i] {
                buf.push(sep);
                put_float(&mut buf, v, f32_normals);
            }
        }
        if let Some(c) = &cloud.curvature {
            buf.push(sep);
            put_float(&mut buf, c[i], f32_curv);
        }
        if let Some(l) = &cloud.labels {
            buf.push(sep);
            put_int(&mut buf, f64::from(l[i]));
        }
        if let Some(l) = &cloud.instances {
            buf.push(sep);
            put_int(&mut buf, f64::from(l[i]));
        }
        for f in &cloud.fields {
            buf.push(sep);
            match f.kind {
                ScalarKind::F32 => put_float(&mut buf, f.values[i], true),
                ScalarKind::F64 => put_float(&mut buf, f.values[i], false),
                _ => put_int(&mut buf, f.values[i]),
            }
        }
        buf.push(b'\n');
        if buf.len() > (1 << 20) - 4096 {
            w.write_all(&buf).map_err(wio(path))?;
            buf.clear();
        }
    }
    w.write_all(&buf).map_err(wio(path))
}

#[cfg(test)]
mod tests {
    //! Column rules of the module table, header names, separators, and the writer round trip.
    use super::*;

    fn read(text: &str) -> Result<PointCloud> {
        read_cloud(Path::new("t.xyz"), text.as_bytes(), &ReadOptions::default())
    }

    #[test]
    fn column_counts_follow_the_documented_table() {
        let c = read("1 2 3\n4 5 6\n").unwrap();
        assert_eq!(c.positions, vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
        assert_eq!(c.position_kind, Some(ScalarKind::F64));

        let c = read("0 0 0 3\n1 1 1 -1\n").unwrap();
        assert_eq!(c.labels, Some(vec![3, -1]), "4 integer columns: label");
        let c = read("0 0 0 0.5\n1 1 1 2\n").unwrap();
        assert!(c.labels.is_none(), "non-integral 4th column is not a label");
        assert_eq!(
            c.field("col_3").map(|f| f.values.clone()),
            Some(vec![0.5, 2.0])
        );

        let c = read("0,0,0,255,0,10\n1,1,1,0,128,0\n").unwrap();
        assert!(!c.float_colors);
        assert_eq!(c.colors.as_ref().unwrap()[1], [0.0, 128.0 / 255.0, 0.0]);
        let c = read("0 0 0 1.0 0 0.5\n").unwrap();
        assert!(c.float_colors, "floats in [0, 1] are float colours");
        let c = read("0 0 0 300 0 1\n").unwrap();
        assert!(c.colors.is_none(), "out-of-range colours stay fields");
        assert_eq!(c.fields.len(), 3);

        let c = read("0 0 0 10 20 30 2\n").unwrap();
        assert_eq!(c.labels, Some(vec![2]));
        assert!(c.colors.is_some());

        let c = read("0 0 0 1 2\n").unwrap();
        assert_eq!(
            c.fields.iter().map(|f| f.name.as_str()).collect::<Vec<_>>(),
            ["col_3", "col_4"]
        );
    }

    #[test]
    fn header_names_map_columns_whatever_their_order() {
        let c = read("//X,Y,Z,R,G,B,Intensity\n1,2,3,10,20,30,0.5\n").unwrap();
        assert_eq!(c.positions, vec![[1.0, 2.0, 3.0]]);
        assert_eq!(
            c.colors.as_ref().unwrap()[0],
            [10.0 / 255.0, 20.0 / 255.0, 30.0 / 255.0]
        );
        assert_eq!(
            c.field("Intensity").map(|f| f.values.clone()),
            Some(vec![0.5])
        );
        let c = read("label z y x\n7 3 2 1\n").unwrap();
        assert_eq!(c.positions, vec![[1.0, 2.0, 3.0]]);
        assert_eq!(c.labels, Some(vec![7]));
        // PTS: a point count first.
        let c = read("2\n1 2 3\n4 5 6\n").unwrap();
        assert_eq!(c.len(), 2);
    }

    #[test]
    fn writer_round_trips_every_attribute() {
        let mut c = PointCloud::from_positions(vec![[0.1, -2.0, 1e-9], [3.0, 0.0, 7.25]]);
        c.colors = Some(vec![[0.0, 1.0, 0.5], [1.0, 0.0, 0.25]]);
        c.float_colors = true;
        c.normals = Some(vec![[0.0, 0.0, 1.0], [0.6, 0.8, 0.0]]);
        c.curvature = Some(vec![0.01, 0.3]);
        c.labels = Some(vec![0, 2]);
        c.instances = Some(vec![-1, 5]);
        c.fields.push(ScalarField {
            name: "intensity".into(),
            kind: ScalarKind::F64,
            values: vec![1.0, 2.5],
        });
        c.position_kind = Some(ScalarKind::F64);
        for sep in [b' ', b','] {
            let mut out = Vec::new();
            write_cloud(Path::new("o.xyz"), &mut out, &c, sep).unwrap();
            let back = read_cloud(Path::new("o.xyz"), &out, &ReadOptions::default()).unwrap();
            assert_eq!(back, c, "separator {:?}", sep as char);
        }
    }
}
