//! STL triangle meshes, binary (the default) or ascii.
//!
//! STL stores each triangle with its own three corners in f32 and a facet normal; it has no
//! shared vertices, colours or vertex normals. The writer computes each facet normal from the
//! corners (right-hand rule, counter-clockwise seen from outside). The reader merges corners
//! with bit-identical coordinates into shared vertices, so a mesh written and read back keeps
//! its faces and (f32-rounded) vertices.

use crate::error::{Error, Result};
use crate::io::wio;
use crate::mesh::TriangleMesh;
use std::collections::HashMap;
use std::io::Write;
use std::path::Path;

const FMT: &str = "STL";

/// True when the bytes look like an ascii STL (`solid` and a `facet` or `endsolid` keyword),
/// rather than a binary one whose 80-byte header happens to start with "solid".
pub fn is_ascii(bytes: &[u8]) -> bool {
    if !bytes.starts_with(b"solid") {
        return false;
    }
    if bytes.len() >= 84 {
        let n = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as usize;
        if n.checked_mul(50).and_then(|b| b.checked_add(84)) == Some(bytes.len()) {
            return false;
        }
    }
    let head = String::from_utf8_lossy(&bytes[..bytes.len().min(1024)]);
    head.contains("facet") || head.contains("endsolid")
}

fn facet_normal(a: [f64; 3], b: [f64; 3], c: [f64; 3]) -> [f64; 3] {
    let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let v = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
    let n = [
        u[1] * v[2] - u[2] * v[1],
        u[2] * v[0] - u[0] * v[2],
        u[0] * v[1] - u[1] * v[0],
    ];
    let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    if l > 0.0 && l.is_finite() {
        [n[0] / l, n[1] / l, n[2] / l]
    } else {
        [0.0; 3]
    }
}

/// Writes a mesh as binary STL (or ascii STL when `ascii`).
pub fn write_mesh(path: &Path, w: &mut dyn Write, mesh: &TriangleMesh, ascii: bool) -> Result<()> {
    let corner = |i: u32| mesh.vertices[i as usize];
    let mut buf: Vec<u8> = Vec::with_capacity(1 << 20);
    if ascii {
        buf.extend_from_slice(b"solid pomona\n");
    } else {
        let faces = u32::try_from(mesh.faces.len()).map_err(|_| {
            Error::InvalidInput(format!(
                "{}: {} faces do not fit a binary STL",
                path.display(),
                mesh.faces.len()
            ))
        })?;
        let mut head = [b' '; 80];
        head[..22].copy_from_slice(b"binary STL from pomona");
        buf.extend_from_slice(&head);
        buf.extend_from_slice(&faces.to_le_bytes());
    }
    for f in &mesh.faces {
        let (a, b, c) = (corner(f[0]), corner(f[1]), corner(f[2]));
        let n = facet_normal(a, b, c);
        if ascii {
            let _ = writeln!(
                buf,
                "  facet normal {} {} {}\n    outer loop",
                n[0] as f32, n[1] as f32, n[2] as f32
            );
            for p in [a, b, c] {
                let _ = writeln!(
                    buf,
                    "      vertex {} {} {}",
                    p[0] as f32, p[1] as f32, p[2] as f32
                );
            }
            buf.extend_from_slice(b"    endloop\n  endfacet\n");
        } else {
            for p in [n, a, b, c] {
                for v in p {
                    buf.extend_from_slice(&(v as f32).to_le_bytes());
                }
            }
            buf.extend_from_slice(&0u16.to_le_bytes());
        }
        if buf.len() > (1 << 20) - 1024 {
            w.write_all(&buf).map_err(wio(path))?;
            buf.clear();
        }
    }
    if ascii {
        buf.extend_from_slice(b"endsolid pomona\n");
    }
    w.write_all(&buf).map_err(wio(path))
}

/// Shares corners with identical coordinates.
#[derive(Default)]
struct Welder {
    index: HashMap<[u32; 3], u32>,
    mesh: TriangleMesh,
}

impl Welder {
    fn vertex(&mut self, p: [f32; 3]) -> u32 {
        let key = p.map(f32::to_bits);
        let next = self.mesh.vertices.len() as u32;
        *self.index.entry(key).or_insert_with(|| {
            self.mesh.vertices.push(p.map(f64::from));
            next
        })
    }
}

/// Parses an STL mesh (binary or ascii) held in memory.
pub fn read_mesh(path: &Path, bytes: &[u8]) -> Result<TriangleMesh> {
    let mut weld = Welder::default();
    if is_ascii(bytes) {
        let text = std::str::from_utf8(bytes).map_err(|e| Error::Malformed {
            path: path.to_path_buf(),
            format: FMT,
            detail: format!("ascii STL with invalid UTF-8 at byte {}", e.valid_up_to()),
        })?;
        let mut corners: Vec<u32> = Vec::with_capacity(3);
        for (ln, line) in text.lines().enumerate() {
            let mut t = line.split_whitespace();
            match t.next() {
                Some("vertex") => {
                    let mut p = [0f32; 3];
                    for v in &mut p {
                        *v = t.next().and_then(|s| s.parse().ok()).ok_or_else(|| {
                            Error::Malformed {
                                path: path.to_path_buf(),
                                format: FMT,
                                detail: format!("line {}: bad vertex `{}`", ln + 1, line.trim()),
                            }
                        })?;
                    }
                    corners.push(weld.vertex(p));
                }
                Some("endloop") => {
                    for k in 1..corners.len().saturating_sub(1) {
                        weld.mesh
                            .faces
                            .push([corners[0], corners[k], corners[k + 1]]);
                    }
                    corners.clear();
                }
                _ => {}
            }
        }
        return Ok(weld.mesh);
    }
    let Some(head) = bytes.get(80..84) else {
        return Err(Error::Truncated {
            path: path.to_path_buf(),
            format: FMT,
            detail: format!("{} bytes, a binary STL needs at least 84", bytes.len()),
        });
    };
    let n = u32::from_le_bytes([head[0], head[1], head[2], head[3]]) as usize;
    let need = n.saturating_mul(50).saturating_add(84);
    if bytes.len() < need {
        return Err(Error::Truncated {
            path: path.to_path_buf(),
            format: FMT,
            detail: format!(
                "header declares {n} triangles ({need} bytes), the file has {} bytes",
                bytes.len()
            ),
        });
    }
    weld.mesh.faces.reserve(n);
    for rec in bytes[84..need].chunks_exact(50) {
        let mut f = [0u32; 3];
        for (k, fk) in f.iter_mut().enumerate() {
            let mut p = [0f32; 3];
            for (a, v) in p.iter_mut().enumerate() {
                let o = 12 + k * 12 + a * 4;
                *v = f32::from_le_bytes([rec[o], rec[o + 1], rec[o + 2], rec[o + 3]]);
            }
            *fk = weld.vertex(p);
        }
        weld.mesh.faces.push(f);
    }
    Ok(weld.mesh)
}
