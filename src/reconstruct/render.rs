//! A small shaded picture of a mesh (orthographic, z-buffered, flat Lambert shading with a
//! headlight and a key light), so a reconstruction can be looked at without a viewer. Returns
//! pixels; the caller writes the PNG.

use crate::mesh::TriangleMesh;

/// Parameters of [`render_mesh`]. `Default`: 480×480, seen from 30° above the xy plane and 35°
/// around the z axis, grey-blue on white.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderParams {
    /// Image width.
    pub width: usize,
    /// Image height.
    pub height: usize,
    /// Azimuth of the view about +z, degrees.
    pub azimuth_deg: f64,
    /// Elevation of the view above the xy plane, degrees.
    pub elevation_deg: f64,
    /// Surface colour in [0, 1].
    pub color: [f64; 3],
    /// Background colour in [0, 1].
    pub background: [f64; 3],
}

impl Default for RenderParams {
    fn default() -> Self {
        RenderParams {
            width: 480,
            height: 480,
            azimuth_deg: 35.0,
            elevation_deg: 30.0,
            color: [0.62, 0.70, 0.85],
            background: [1.0, 1.0, 1.0],
        }
    }
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn normalize(a: [f64; 3]) -> [f64; 3] {
    let n = dot(a, a).sqrt();
    if n > 0.0 { a.map(|x| x / n) } else { a }
}

/// Renders the mesh to 8-bit RGB, row-major `width × height × 3`; the mesh fills 90 % of the
/// frame. Both sides of a face are lit, so a badly oriented mesh still shows its shape.
pub fn render_mesh(m: &TriangleMesh, p: &RenderParams) -> Vec<u8> {
    let (w, h) = (p.width.max(1), p.height.max(1));
    let bg = p
        .background
        .map(|c| (c.clamp(0.0, 1.0) * 255.0).round() as u8);
    let mut img: Vec<u8> = (0..w * h).flat_map(|_| bg).collect();
    if m.vertices.is_empty() {
        return img;
    }
    let (az, el) = (p.azimuth_deg.to_radians(), p.elevation_deg.to_radians());
    // View direction towards the camera, and the image axes.
    let back = [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()];
    let right = normalize(cross([0.0, 0.0, 1.0], back));
    let up = cross(back, right);
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for v in &m.vertices {
        for k in 0..3 {
            lo[k] = lo[k].min(v[k]);
            hi[k] = hi[k].max(v[k]);
        }
    }
    let c = [0, 1, 2].map(|k| 0.5 * (lo[k] + hi[k]));
    let scr: Vec<[f64; 3]> = m
        .vertices
        .iter()
        .map(|v| {
            let d = sub(*v, c);
            [dot(d, right), dot(d, up), dot(d, back)]
        })
        .collect();
    let ext = scr
        .iter()
        .map(|s| s[0].abs().max(s[1].abs()))
        .fold(0.0, f64::max)
        .max(1e-300);
    let scale = 0.45 * w.min(h) as f64 / ext;
    let to_px = |s: [f64; 3]| {
        [
            0.5 * (w as f64 - 1.0) + s[0] * scale,
            0.5 * (h as f64 - 1.0) - s[1] * scale,
            s[2],
        ]
    };
    let key = normalize([0.4, 0.6, 0.7]);
    let mut zbuf = vec![f64::NEG_INFINITY; w * h];
    for f in &m.faces {
        let g = |i: u32| scr.get(i as usize).copied();
        let (Some(a), Some(b), Some(cc)) = (g(f[0]), g(f[1]), g(f[2])) else {
            continue;
        };
        let n = normalize(cross(sub(b, a), sub(cc, a)));
        let nz = n[2].abs();
        let shade =
            0.25 + 0.45 * nz + 0.30 * dot(if n[2] < 0.0 { n.map(|x| -x) } else { n }, key).max(0.0);
        let col = p
            .color
            .map(|x| ((x * shade).clamp(0.0, 1.0) * 255.0).round() as u8);
        let (pa, pb, pc) = (to_px(a), to_px(b), to_px(cc));
        let area = (pb[0] - pa[0]) * (pc[1] - pa[1]) - (pb[1] - pa[1]) * (pc[0] - pa[0]);
        if area.abs() < 1e-12 {
            continue;
        }
        let x0 = pa[0].min(pb[0]).min(pc[0]).floor().max(0.0) as usize;
        let x1 = (pa[0].max(pb[0]).max(pc[0]).ceil() as usize).min(w - 1);
        let y0 = pa[1].min(pb[1]).min(pc[1]).floor().max(0.0) as usize;
        let y1 = (pa[1].max(pb[1]).max(pc[1]).ceil() as usize).min(h - 1);
        for y in y0..=y1 {
            for x in x0..=x1 {
                let (px, py) = (x as f64, y as f64);
                let w0 = ((pb[0] - px) * (pc[1] - py) - (pb[1] - py) * (pc[0] - px)) / area;
                let w1 = ((pc[0] - px) * (pa[1] - py) - (pc[1] - py) * (pa[0] - px)) / area;
                let w2 = 1.0 - w0 - w1;
                if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
                    continue;
                }
                let z = w0 * pa[2] + w1 * pb[2] + w2 * pc[2];
                let i = y * w + x;
                if z > zbuf[i] {
                    zbuf[i] = z;
                    img[3 * i..3 * i + 3].copy_from_slice(&col);
                }
            }
        }
    }
    img
}
