//! Wavefront OBJ meshes: `v`, `vt`, `vn` and `f` (every index form: `v`, `v/vt`, `v//vn`,
//! `v/vt/vn`, negative = relative), polygons fan-triangulated, `mtllib` / `usemtl` materials with
//! their `map_Kd` texture resolved relative to the OBJ file.
//!
//! Two levels:
//! - [`read_mesh`] / [`write_mesh`]: the plain [`TriangleMesh`] (positions, faces, optional
//!   per-vertex normals and `v x y z r g b` colours) that [`crate::io`] dispatches to.
//! - [`read_obj`] / [`write_obj`]: the whole [`ObjModel`], with per-corner texture coordinates
//!   and normals and the materials, which a texture-mapped renderer (the turntable synthesiser)
//!   needs. Writing a model and reading it back gives the same model: numbers are written with
//!   Rust's shortest round-trip formatting, so no digit is lost.
//!
//! `o`, `g`, `s`, `l`, `p`, comments and unknown statements are ignored. Every problem is an
//! [`Error::Malformed`] naming the file and the 1-based line.

use crate::error::{Error, Result};
use crate::mesh::TriangleMesh;
use std::io::Write;
use std::path::{Path, PathBuf};

const FORMAT: &str = "OBJ";

/// One corner of an OBJ face: 0-based indices into positions, texture coordinates and normals.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ObjCorner {
    /// Index into [`ObjModel::positions`].
    pub v: u32,
    /// Index into [`ObjModel::texcoords`], when the corner has one.
    pub vt: Option<u32>,
    /// Index into [`ObjModel::normals`], when the corner has one.
    pub vn: Option<u32>,
}

/// A material from an `.mtl` library (only what rendering needs).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ObjMaterial {
    /// The `newmtl` name.
    pub name: String,
    /// Diffuse colour `Kd`, when given.
    pub diffuse: Option<[f64; 3]>,
    /// The `map_Kd` texture, resolved relative to the `.mtl` file.
    pub diffuse_map: Option<PathBuf>,
}

/// Everything an OBJ file says about its mesh, with per-corner attributes kept.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ObjModel {
    /// `v` positions.
    pub positions: Vec<[f64; 3]>,
    /// `v x y z r g b` colours in [0, 1], when every `v` line has them.
    pub colors: Option<Vec<[f64; 3]>>,
    /// `vt` texture coordinates (u, v); a third `w` is dropped.
    pub texcoords: Vec<[f64; 2]>,
    /// `vn` normals as written (not normalised).
    pub normals: Vec<[f64; 3]>,
    /// Triangles (polygons fan-triangulated around their first corner).
    pub triangles: Vec<[ObjCorner; 3]>,
    /// Per triangle, the index into [`ObjModel::material_names`] of the `usemtl` in force.
    pub triangle_materials: Vec<Option<u32>>,
    /// Material names in order of first `usemtl`.
    pub material_names: Vec<String>,
    /// `mtllib` references exactly as written in the file.
    pub material_libraries: Vec<String>,
    /// Materials read from those libraries (libraries that do not exist are skipped).
    pub materials: Vec<ObjMaterial>,
}

impl ObjModel {
    /// The texture of the first material in use that has a `map_Kd` (resolved path).
    pub fn diffuse_texture(&self) -> Option<&Path> {
        let used = self.triangle_materials.iter().flatten().copied();
        let mut names: Vec<&str> = Vec::new();
        for m in used {
            if let Some(n) = self.material_names.get(m as usize)
                && !names.contains(&n.as_str())
            {
                names.push(n);
            }
        }
        names
            .iter()
            .filter_map(|n| self.materials.iter().find(|m| m.name == *n))
            .chain(self.materials.iter())
            .find_map(|m| m.diffuse_map.as_deref())
    }

    /// The plain mesh: positions and position faces; per-vertex normals (normalised) when every
    /// corner of a vertex refers to the same `vn`; colours when the `v` lines had them.
    pub fn to_mesh(&self) -> TriangleMesh {
        let faces = self
            .triangles
            .iter()
            .map(|t| [t[0].v, t[1].v, t[2].v])
            .collect();
        TriangleMesh {
            vertices: self.positions.clone(),
            faces,
            vertex_normals: self.per_vertex_normals(),
            vertex_colors: self.colors.clone(),
        }
    }

    fn per_vertex_normals(&self) -> Option<Vec<[f64; 3]>> {
        if self.normals.is_empty() || self.triangles.is_empty() {
            return None;
        }
        let mut chosen: Vec<Option<u32>> = vec![None; self.positions.len()];
        for c in self.triangles.iter().flatten() {
            let n = c.vn?;
            let slot = chosen.get_mut(c.v as usize)?;
            match slot {
                None => *slot = Some(n),
                Some(prev) if *prev == n => {}
                Some(_) => return None,
            }
        }
        chosen
            .iter()
            .map(|c| {
                let n = self.normals.get((*c)? as usize)?;
                let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
                // Already-unit normals are kept bit for bit, so write → read is lossless.
                if (len - 1.0).abs() <= 4.0 * f64::EPSILON {
                    return Some(*n);
                }
                (len > 0.0 && len.is_finite()).then(|| [n[0] / len, n[1] / len, n[2] / len])
            })
            .collect()
    }

    /// A model holding a plain mesh (normals become per-corner `vn` with the vertex index).
    pub fn from_mesh(mesh: &TriangleMesh) -> ObjModel {
        let has_n = mesh
            .vertex_normals
            .as_ref()
            .is_some_and(|n| n.len() == mesh.vertices.len());
        let triangles = mesh
            .faces
            .iter()
            .map(|f| {
                f.map(|v| ObjCorner {
                    v,
                    vt: None,
                    vn: has_n.then_some(v),
                })
            })
            .collect::<Vec<_>>();
        ObjModel {
            positions: mesh.vertices.clone(),
            colors: mesh
                .vertex_colors
                .clone()
                .filter(|c| c.len() == mesh.vertices.len()),
            texcoords: Vec::new(),
            normals: if has_n {
                mesh.vertex_normals.clone().unwrap_or_default()
            } else {
                Vec::new()
            },
            triangle_materials: vec![None; triangles.len()],
            triangles,
            material_names: Vec::new(),
            material_libraries: Vec::new(),
            materials: Vec::new(),
        }
    }
}

fn malformed(path: &Path, line: usize, detail: impl std::fmt::Display) -> Error {
    Error::Malformed {
        path: path.to_path_buf(),
        format: FORMAT,
        detail: format!("line {line}: {detail}"),
    }
}

fn parse_f64(path: &Path, line: usize, tok: &str, what: &str) -> Result<f64> {
    let x: f64 = tok
        .parse()
        .map_err(|_| malformed(path, line, format!("{what}: `{tok}` is not a number")))?;
    if !x.is_finite() {
        return Err(malformed(
            path,
            line,
            format!("{what}: `{tok}` is not finite"),
        ));
    }
    Ok(x)
}

fn parse_floats<'a>(
    path: &Path,
    line: usize,
    toks: impl Iterator<Item = &'a str>,
    what: &str,
) -> Result<Vec<f64>> {
    toks.map(|t| parse_f64(path, line, t, what)).collect()
}

/// Resolves a 1-based (or negative, relative) OBJ index against `count` elements seen so far.
fn resolve(path: &Path, line: usize, tok: &str, count: usize, what: &str) -> Result<u32> {
    let i: i64 = tok.parse().map_err(|_| {
        malformed(
            path,
            line,
            format!("{what} index `{tok}` is not an integer"),
        )
    })?;
    let idx = if i > 0 {
        i - 1
    } else if i < 0 {
        count as i64 + i
    } else {
        return Err(malformed(
            path,
            line,
            format!("{what} index 0 (indices start at 1)"),
        ));
    };
    if idx < 0 || idx >= count as i64 || idx > u32::MAX as i64 {
        return Err(malformed(
            path,
            line,
            format!("{what} index {i} out of range ({count} defined so far)"),
        ));
    }
    Ok(idx as u32)
}

/// Parses an OBJ file already read into memory, with per-corner attributes and materials.
///
/// `mtllib` libraries are read from disk relative to `path` (an absent library is skipped, as
/// most viewers do; a malformed one is an error). Texture paths are resolved relative to the
/// library.
pub fn read_obj(path: &Path, bytes: &[u8]) -> Result<ObjModel> {
    let text = std::str::from_utf8(bytes).map_err(|e| Error::Malformed {
        path: path.to_path_buf(),
        format: FORMAT,
        detail: format!("not UTF-8 text (byte {})", e.valid_up_to()),
    })?;
    let mut m = ObjModel::default();
    let mut colors: Vec<[f64; 3]> = Vec::new();
    let mut all_colored = true;
    let mut current_mat: Option<u32> = None;
    let mut poly: Vec<ObjCorner> = Vec::new();
    for (li, raw) in text.lines().enumerate() {
        let line = li + 1;
        let content = raw.split('#').next().unwrap_or("");
        let mut toks = content.split_whitespace();
        let Some(key) = toks.next() else { continue };
        match key {
            "v" => {
                let vals = parse_floats(path, line, toks, "vertex coordinate")?;
                let (p, c) = match vals.len() {
                    3 | 4 => ([vals[0], vals[1], vals[2]], None),
                    6 => (
                        [vals[0], vals[1], vals[2]],
                        Some([vals[3], vals[4], vals[5]]),
                    ),
                    7 => (
                        [vals[0], vals[1], vals[2]],
                        Some([vals[4], vals[5], vals[6]]),
                    ),
                    n => {
                        return Err(malformed(
                            path,
                            line,
                            format!("`v` needs 3, 4, 6 or 7 numbers, found {n}"),
                        ));
                    }
                };
                m.positions.push(p);
                match c {
                    Some(c) => colors.push(c),
                    None => all_colored = false,
                }
            }
            "vt" => {
                let vals = parse_floats(path, line, toks, "texture coordinate")?;
                if vals.is_empty() || vals.len() > 3 {
                    return Err(malformed(
                        path,
                        line,
                        format!("`vt` needs 1 to 3 numbers, found {}", vals.len()),
                    ));
                }
                m.texcoords
                    .push([vals[0], vals.get(1).copied().unwrap_or(0.0)]);
            }
            "vn" => {
                let vals = parse_floats(path, line, toks, "normal component")?;
                if vals.len() != 3 {
                    return Err(malformed(
                        path,
                        line,
                        format!("`vn` needs 3 numbers, found {}", vals.len()),
                    ));
                }
                m.normals.push([vals[0], vals[1], vals[2]]);
            }
            "f" => {
                poly.clear();
                for tok in toks {
                    let mut parts = tok.split('/');
                    let v = parts.next().unwrap_or("");
                    let vt = parts.next();
                    let vn = parts.next();
                    if parts.next().is_some() {
                        return Err(malformed(path, line, format!("face corner `{tok}`")));
                    }
                    let v = resolve(path, line, v, m.positions.len(), "vertex")?;
                    let vt = match vt {
                        Some(s) if !s.is_empty() => {
                            Some(resolve(path, line, s, m.texcoords.len(), "texture")?)
                        }
                        _ => None,
                    };
                    let vn = match vn {
                        Some(s) if !s.is_empty() => {
                            Some(resolve(path, line, s, m.normals.len(), "normal")?)
                        }
                        Some(_) => {
                            return Err(malformed(path, line, format!("face corner `{tok}`")));
                        }
                        None => None,
                    };
                    poly.push(ObjCorner { v, vt, vn });
                }
                if poly.len() < 3 {
                    return Err(malformed(
                        path,
                        line,
                        format!("face with {} corners (at least 3 needed)", poly.len()),
                    ));
                }
                for i in 1..poly.len() - 1 {
                    m.triangles.push([poly[0], poly[i], poly[i + 1]]);
                    m.triangle_materials.push(current_mat);
                }
            }
            "usemtl" => {
                let name = content.trim_start()[key.len()..].trim().to_string();
                let idx = match m.material_names.iter().position(|n| *n == name) {
                    Some(i) => i,
                    None => {
                        m.material_names.push(name);
                        m.material_names.len() - 1
                    }
                };
                current_mat = Some(idx as u32);
            }
            "mtllib" => {
                let lib = content.trim_start()[key.len()..].trim().to_string();
                if lib.is_empty() {
                    return Err(malformed(path, line, "`mtllib` without a file name"));
                }
                let lib_path = path.parent().unwrap_or(Path::new("")).join(&lib);
                if let Ok(bytes) = std::fs::read(&lib_path) {
                    m.materials.extend(read_mtl(&lib_path, &bytes)?);
                }
                m.material_libraries.push(lib);
            }
            _ => {}
        }
    }
    if all_colored && !m.positions.is_empty() {
        m.colors = Some(colors);
    }
    Ok(m)
}

/// Parses an `.mtl` material library (`newmtl`, `Kd`, `map_Kd`); texture paths are resolved
/// relative to `path`. Options of `map_Kd` (`-s`, `-o`, …) are skipped: the last token is the file.
pub fn read_mtl(path: &Path, bytes: &[u8]) -> Result<Vec<ObjMaterial>> {
    let text = String::from_utf8_lossy(bytes);
    let dir = path.parent().unwrap_or(Path::new(""));
    let mut out: Vec<ObjMaterial> = Vec::new();
    for (li, raw) in text.lines().enumerate() {
        let line = li + 1;
        let content = raw.split('#').next().unwrap_or("");
        let mut toks = content.split_whitespace();
        let Some(key) = toks.next() else { continue };
        let mtl_err = |d: &str| Error::Malformed {
            path: path.to_path_buf(),
            format: "MTL",
            detail: format!("line {line}: {d}"),
        };
        match key {
            "newmtl" => out.push(ObjMaterial {
                name: content.trim_start()[key.len()..].trim().to_string(),
                ..Default::default()
            }),
            "Kd" => {
                let vals: Vec<f64> = toks
                    .map(|t| t.parse::<f64>().ok().filter(|x| x.is_finite()))
                    .collect::<Option<_>>()
                    .ok_or_else(|| mtl_err("`Kd` values are not finite numbers"))?;
                let cur = out
                    .last_mut()
                    .ok_or_else(|| mtl_err("`Kd` before `newmtl`"))?;
                if vals.len() != 3 {
                    return Err(mtl_err("`Kd` needs 3 numbers"));
                }
                cur.diffuse = Some([vals[0], vals[1], vals[2]]);
            }
            "map_Kd" => {
                let file = toks
                    .next_back()
                    .ok_or_else(|| mtl_err("`map_Kd` without a file"))?;
                let cur = out
                    .last_mut()
                    .ok_or_else(|| mtl_err("`map_Kd` before `newmtl`"))?;
                cur.diffuse_map = Some(dir.join(file));
            }
            _ => {}
        }
    }
    Ok(out)
}

/// Parses an OBJ file already read into memory (polygons are fan-triangulated).
pub fn read_mesh(path: &Path, bytes: &[u8]) -> Result<TriangleMesh> {
    Ok(read_obj(path, bytes)?.to_mesh())
}

/// Writes a mesh as OBJ: `v x y z [r g b]`, `vn` when it has normals, and `f a//a` (or `f a`).
pub fn write_mesh(path: &Path, w: &mut dyn Write, mesh: &TriangleMesh) -> Result<()> {
    write_obj(path, w, &ObjModel::from_mesh(mesh))
}

/// Writes a whole model: positions (with colours), `vt`, `vn`, `mtllib` references as written,
/// `usemtl` switches and faces with every index they had. Numbers use the shortest decimal that
/// reads back to the same f64, so [`read_obj`] returns an equal model.
pub fn write_obj(path: &Path, w: &mut dyn Write, model: &ObjModel) -> Result<()> {
    let io = |e| Error::io(path, e);
    let n = model.positions.len();
    if let Some(bad) = model.triangles.iter().flatten().find(|c| {
        c.v as usize >= n
            || c.vt.is_some_and(|t| t as usize >= model.texcoords.len())
            || c.vn.is_some_and(|t| t as usize >= model.normals.len())
    }) {
        return Err(Error::InvalidInput(format!(
            "{}: OBJ face corner {bad:?} refers past the {n} vertices, {} texture coordinates or {} normals",
            path.display(),
            model.texcoords.len(),
            model.normals.len()
        )));
    }
    writeln!(w, "# written by pomona {}", env!("CARGO_PKG_VERSION")).map_err(io)?;
    writeln!(w, "# vertices: {n}, triangles: {}", model.triangles.len()).map_err(io)?;
    for lib in &model.material_libraries {
        writeln!(w, "mtllib {lib}").map_err(io)?;
    }
    let colors = model.colors.as_ref().filter(|c| c.len() == n);
    for (i, p) in model.positions.iter().enumerate() {
        match colors.and_then(|c| c.get(i)) {
            Some(c) => writeln!(w, "v {} {} {} {} {} {}", p[0], p[1], p[2], c[0], c[1], c[2]),
            None => writeln!(w, "v {} {} {}", p[0], p[1], p[2]),
        }
        .map_err(io)?;
    }
    for t in &model.texcoords {
        writeln!(w, "vt {} {}", t[0], t[1]).map_err(io)?;
    }
    for v in &model.normals {
        writeln!(w, "vn {} {} {}", v[0], v[1], v[2]).map_err(io)?;
    }
    let mut current: Option<u32> = None;
    for (i, t) in model.triangles.iter().enumerate() {
        let mat = model.triangle_materials.get(i).copied().flatten();
        if mat != current
            && let Some(name) = mat.and_then(|m| model.material_names.get(m as usize))
        {
            writeln!(w, "usemtl {name}").map_err(io)?;
            current = mat;
        }
        let mut s = String::from("f");
        for c in t {
            s.push(' ');
            s.push_str(&(c.v + 1).to_string());
            match (c.vt, c.vn) {
                (None, None) => {}
                (Some(vt), None) => s.push_str(&format!("/{}", vt + 1)),
                (None, Some(vn)) => s.push_str(&format!("//{}", vn + 1)),
                (Some(vt), Some(vn)) => s.push_str(&format!("/{}/{}", vt + 1, vn + 1)),
            }
        }
        writeln!(w, "{s}").map_err(io)?;
    }
    Ok(())
}

/// An RGB texture image in memory (row 0 at the top), colours in [0, 1].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Texture {
    /// Width in texels.
    pub width: usize,
    /// Height in texels.
    pub height: usize,
    /// Row-major texels, `width × height` of them.
    pub rgb: Vec<[f64; 3]>,
}

impl Texture {
    /// The nearest texel at texture coordinate `uv` (OBJ convention: v = 0 is the bottom row):
    /// column ⌊u·W⌋, row ⌊(1 − v)·H⌋, clamped to the image (the convention of the c_ycb oracle).
    pub fn sample(&self, uv: [f64; 2]) -> [f64; 3] {
        if self.width == 0 || self.height == 0 {
            return [0.5, 0.5, 0.5];
        }
        let clamp = |x: f64, n: usize| {
            if x.is_finite() {
                (x.floor().max(0.0) as usize).min(n - 1)
            } else {
                0
            }
        };
        let col = clamp(uv[0] * self.width as f64, self.width);
        let row = clamp((1.0 - uv[1]) * self.height as f64, self.height);
        self.rgb
            .get(row * self.width + col)
            .copied()
            .unwrap_or([0.5, 0.5, 0.5])
    }
}

/// Reads a texture image (PNG or JPEG, by content) through the `image` crate.
pub fn read_texture(path: &Path) -> Result<Texture> {
    let img = image::ImageReader::open(path)
        .map_err(|e| Error::io(path, e))?
        .with_guessed_format()
        .map_err(|e| Error::io(path, e))?
        .decode()
        .map_err(|e| Error::Malformed {
            path: path.to_path_buf(),
            format: "texture image",
            detail: e.to_string(),
        })?
        .to_rgb8();
    let (w, h) = img.dimensions();
    let rgb = img
        .pixels()
        .map(|p| p.0.map(|c| f64::from(c) / 255.0))
        .collect();
    Ok(Texture {
        width: w as usize,
        height: h as usize,
        rgb,
    })
}
