//! Edge-section turntable reconstruction (ALGORITHMS.md §12.3 steps 3–5, seed 000), meshed
//! directly by linking consecutive sections instead of in Blender.
//!
//! The camera looks perpendicular to the rotation axis, which is horizontal in the image: image
//! column ↔ axis coordinate z, distance from the axis row ↔ radius r. The axis row is found in
//! the images themselves: the view half a turn later is the mirror image of a view about the axis,
//! so the top edge of view k and the bottom edge of view k + K/2 are equidistant from it.
//!
//! Two section rules:
//! - [`SectionRule::SectionView`] is seed 000's: the radius in the section plane of view k comes
//!   from view k's edge alone, r = |y − y_axis|·s (with the perspective factor when the camera
//!   distance is known). Each section sees only its own silhouette, so the mesh is not the
//!   visual hull: it overshoots where a section is seen through the object's own width.
//! - [`SectionRule::AllViews`] (default) walks out from the axis along each section direction and
//!   stops at the first point that leaves *any* view's silhouette: every vertex lies on the
//!   boundary of the 36-view visual hull, so the mesh is the hull itself sampled on the
//!   (θ, z) grid. With two directions per view (every 5°) the corners of the hull's
//!   cross-section polygon, which lie half-way between the tangent directions, are sampled too.
//!
//! Every section ray is marched in each view's image with sub-pixel steps and the exit bisected,
//! so the result is exact up to the pixel grid of the masks.

use crate::error::{Error, Result};
use crate::mesh::TriangleMesh;
use crate::reconstruct::silhouette::Mask;
#[cfg(doc)]
use crate::reconstruct::silhouette::edge_pixels;
use rayon::prelude::*;

/// How image coordinates map to lengths in the section plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SectionCamera {
    /// Telecentric view: `scale` length units per pixel everywhere (seed 000's s).
    Orthographic {
        /// Length per pixel.
        scale: f64,
    },
    /// Pinhole camera `distance` from the axis with focal length `focal_px` pixels (square
    /// pixels); lengths come out in the unit of `distance`.
    Perspective {
        /// Focal length in pixels.
        focal_px: f64,
        /// Camera centre to rotation axis.
        distance: f64,
    },
}

/// Which silhouettes bound a section radius.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SectionRule {
    /// Seed 000: only the view whose section plane holds the direction (top half of the image).
    SectionView,
    /// The visual hull: every view.
    AllViews,
}

/// Parameters of [`reconstruct_edge_sections`]. `Default`: 36 views 10° apart, 200 rows,
/// two directions per view, all views, axis and turning direction found from the images.
#[derive(Debug, Clone, PartialEq)]
pub struct SectionParams {
    /// The camera model.
    pub camera: SectionCamera,
    /// Rotation between consecutive images, degrees (10). K·step must make a full turn.
    pub step_deg: f64,
    /// Turning direction σ = ±1 (+1: counter-clockwise about +z, the `synth turntable`
    /// convention); `None` = tried both ways, keeping the larger hull (the wrong direction
    /// carves away consistent parts).
    pub direction: Option<f64>,
    /// Axis row in pixels; `None` = found from mirror pairs of views.
    pub axis_row: Option<f64>,
    /// Image column where the axis meets the optical axis (z = 0); `None` = image centre.
    pub axis_col: Option<f64>,
    /// Number of z rows M (200).
    pub rows: usize,
    /// Section directions per view (2: every Δθ/2).
    pub directions_per_view: usize,
    /// Section rule.
    pub rule: SectionRule,
}

impl Default for SectionParams {
    fn default() -> Self {
        SectionParams {
            camera: SectionCamera::Orthographic { scale: 1.0 },
            step_deg: 10.0,
            direction: None,
            axis_row: None,
            axis_col: None,
            rows: 200,
            directions_per_view: 2,
            rule: SectionRule::AllViews,
        }
    }
}

/// What the edge-section path found and built.
#[derive(Debug, Clone)]
pub struct SectionResult {
    /// Welded, outward, closed mesh in the object frame (axis = z through the origin).
    pub mesh: TriangleMesh,
    /// Axis row used, pixels.
    pub axis_row: f64,
    /// Slope of the axis row across the image (pixels per pixel) from the mirror pairs; a
    /// large value means the axis is not horizontal and the sections are distorted.
    pub axis_tilt: f64,
    /// Turning direction used.
    pub direction: f64,
    /// Section directions φ_i (radians, object frame).
    pub phis: Vec<f64>,
    /// Row positions z_j.
    pub zs: Vec<f64>,
    /// Radii `radii[i][j]` along φ_i at z_j.
    pub radii: Vec<Vec<f64>>,
}

/// Column-wise extreme foreground rows: (top, bottom) per column. The topmost and bottommost
/// foreground pixels of a column always have a background neighbour, so these are also the
/// extremes of the 3×3-kernel edge image ([`edge_pixels`]) — computed here without it.
fn column_extremes(edge: &Mask) -> Vec<Option<(usize, usize)>> {
    let mut out = vec![None; edge.width];
    let Some((_, _, y0, y1)) = edge.foreground_box() else {
        return out;
    };
    for y in y0..=y1 {
        for (x, o) in out.iter_mut().enumerate() {
            if edge.data[y * edge.width + x] {
                *o = Some(match *o {
                    None => (y, y),
                    Some((t, _)) => (t, y),
                });
            }
        }
    }
    out
}

fn median(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    Some(v[v.len() / 2])
}

/// Finds the axis row: for each view k and column, (top edge of k + bottom edge of k + K/2)/2;
/// the median over all, and the least-squares slope of those midpoints across columns. Without
/// mirror pairs (odd K), the column-median of (top + bottom)/2 in each view, valid only for
/// axisymmetric silhouettes.
pub fn find_axis_row(masks: &[Mask]) -> Result<(f64, f64)> {
    let ext: Vec<_> = masks.par_iter().map(column_extremes).collect();
    let k = masks.len();
    let mut mids: Vec<(f64, f64)> = Vec::new();
    for a in 0..k {
        let b = if k.is_multiple_of(2) {
            (a + k / 2) % k
        } else {
            a
        };
        let (ea, eb) = (&ext[a], &ext[b]);
        for (x, (ta, tb)) in ea.iter().zip(eb).enumerate() {
            if let (Some((top, _)), Some((_, bot))) = (ta, tb) {
                mids.push((x as f64, (*top as f64 + *bot as f64) / 2.0));
            }
        }
    }
    let mut ys: Vec<f64> = mids.iter().map(|m| m.1).collect();
    let row = median(&mut ys)
        .ok_or_else(|| Error::InvalidInput("no silhouette edge in any image".into()))?;
    let n = mids.len() as f64;
    let mx = mids.iter().map(|m| m.0).sum::<f64>() / n;
    let my = mids.iter().map(|m| m.1).sum::<f64>() / n;
    let sxx: f64 = mids.iter().map(|m| (m.0 - mx).powi(2)).sum();
    let sxy: f64 = mids.iter().map(|m| (m.0 - mx) * (m.1 - my)).sum();
    let tilt = if sxx > 0.0 { sxy / sxx } else { 0.0 };
    Ok((row, tilt))
}

/// One view's projection of object points.
#[derive(Clone, Copy)]
struct ViewProj {
    u0: f64,
    v0: f64,
    camera: SectionCamera,
}

impl ViewProj {
    /// Pixel of the point at distance t from the axis along φ, at height z, given cos/sin of
    /// φ + σθ_k precomputed in (c, s).
    #[inline]
    fn project(&self, c: f64, s: f64, t: f64, z: f64) -> (f64, f64) {
        let (wx, wy) = (t * c, t * s);
        match self.camera {
            SectionCamera::Orthographic { scale } => (self.u0 + z / scale, self.v0 + wx / scale),
            SectionCamera::Perspective { focal_px, distance } => {
                let depth = distance + wy;
                (
                    self.u0 + focal_px * z / depth,
                    self.v0 + focal_px * wx / depth,
                )
            }
        }
    }
}

/// Length per pixel at the axis.
fn axis_scale(c: SectionCamera) -> f64 {
    match c {
        SectionCamera::Orthographic { scale } => scale,
        SectionCamera::Perspective { focal_px, distance } => distance / focal_px,
    }
}

/// Chessboard distance from each foreground pixel to the nearest background pixel (0 on the
/// background; outside the image is background). A lower bound on the Euclidean distance, so a
/// ray may safely jump `d − 1` pixels.
pub fn chessboard_distance(m: &Mask) -> Vec<u16> {
    let (w, h) = (m.width, m.height);
    let mut d = vec![0u16; w * h];
    if let Some(t) = Traced::new(m) {
        for (y, row) in t.dist.chunks_exact(t.cw).enumerate() {
            let o = (t.y0 + y) * w + t.x0;
            d[o..o + t.cw].copy_from_slice(row);
        }
    }
    d
}

/// A mask's chessboard distance on the bounding box of its foreground (everything outside the
/// box is background, distance 0), row-major `cw × ch` from pixel (x0, y0).
struct Traced {
    x0: usize,
    y0: usize,
    cw: usize,
    ch: usize,
    dist: Vec<u16>,
}

impl Traced {
    /// The two-pass chessboard distance of [`chessboard_distance`] on the foreground box:
    /// pixels outside the box are background, just as outside the image, so the box alone
    /// gives the same values. `None` for an empty mask.
    fn new(m: &Mask) -> Option<Traced> {
        let (x0, x1, y0, y1) = m.foreground_box()?;
        let (cw, ch) = (x1 + 1 - x0, y1 + 1 - y0);
        let mut d = vec![0u16; cw * ch];
        let (wi, hi) = (cw as i64, ch as i64);
        let at = |d: &[u16], x: i64, y: i64| -> u16 {
            if x < 0 || y < 0 || x >= wi || y >= hi {
                0
            } else {
                d[y as usize * cw + x as usize]
            }
        };
        for y in 0..ch {
            let row = &m.data[(y0 + y) * m.width + x0..][..cw];
            for (x, &fg) in row.iter().enumerate() {
                if !fg {
                    continue;
                }
                let (xi, yi) = (x as i64, y as i64);
                let mut v = u16::MAX;
                for (dx, dy) in [(-1, 0), (-1, -1), (0, -1), (1, -1)] {
                    v = v.min(at(&d, xi + dx, yi + dy));
                }
                d[y * cw + x] = v.saturating_add(1);
            }
        }
        for y in (0..ch).rev() {
            for x in (0..cw).rev() {
                let i = y * cw + x;
                if d[i] == 0 {
                    continue;
                }
                let (xi, yi) = (x as i64, y as i64);
                let mut v = d[i];
                for (dx, dy) in [(1i64, 0i64), (1, 1), (0, 1), (-1, 1)] {
                    v = v.min(at(&d, xi + dx, yi + dy).saturating_add(1));
                }
                d[i] = v;
            }
        }
        Some(Traced {
            x0,
            y0,
            cw,
            ch,
            dist: d,
        })
    }

    /// The distance at the pixel whose centre is nearest to (u, v); 0 off the box. Positive
    /// exactly where [`Mask::at`] is `true`.
    #[inline]
    fn free(&self, u: f64, v: f64) -> u16 {
        if !(u > -0.5 && v > -0.5) {
            return 0;
        }
        let (x, y) = ((u + 0.5) as usize, (v + 0.5) as usize);
        let (Some(x), Some(y)) = (x.checked_sub(self.x0), y.checked_sub(self.y0)) else {
            return 0;
        };
        if x >= self.cw || y >= self.ch {
            return 0;
        }
        self.dist[y * self.cw + x]
    }
}

/// First exit of the ray (φ, z) from view `m` before `t_stop`, or `t_stop` when none: sphere
/// tracing on the chessboard distance (jumps that cannot skip a background pixel), then a
/// bisection of the last step.
fn exit_in_view(m: &Traced, p: &ViewProj, c: f64, s: f64, z: f64, t_stop: f64, px: f64) -> f64 {
    // Pixel speed bound: |d(u, v)/dt| ≤ (|c| + |s|·(|z| + t)/d)/px·(1 + slack).
    let speed = match p.camera {
        SectionCamera::Orthographic { .. } => c.abs() / px,
        SectionCamera::Perspective { distance, .. } => {
            (c.abs() + s.abs() * (z.abs() + t_stop) / distance) / px * 1.3
        }
    };
    let min_dt = if speed > 1e-9 { 0.5 / speed } else { t_stop };
    let mut t0 = 0.0;
    let (ua, va) = p.project(c, s, 0.0, z);
    let mut d0 = m.free(ua, va);
    // No exit when the pixels the segment crosses are all foreground, which the march below
    // would then confirm step by step: every pixel within chessboard distance d − 1 of a
    // pixel of distance d is foreground, and a point q of the segment rounds to a pixel less
    // than |q − P|∞ + 1 from the pixel of P, so the two end balls cover the segment when its
    // length L∞ ≤ (d0 − 1) + (d1 − 1). Same result, one projection instead of the march.
    if t_stop > 0.0 && d0 > 0 {
        let (ub, vb) = p.project(c, s, t_stop, z);
        let d1 = m.free(ub, vb);
        let len = (ub - ua).abs().max((vb - va).abs());
        if d1 > 0 && len + 1e-6 <= f64::from(d0) + f64::from(d1) - 2.0 {
            return t_stop;
        }
    }
    while t0 < t_stop {
        let jump = if speed > 1e-9 {
            (f64::from(d0) - 1.0).max(0.0) / speed
        } else {
            t_stop
        };
        let t1 = (t0 + jump.max(min_dt)).min(t_stop);
        let (u, v) = p.project(c, s, t1, z);
        let d1 = m.free(u, v);
        if d1 == 0 {
            let (mut lo, mut hi) = (t0, t1);
            for _ in 0..8 {
                let mid = 0.5 * (lo + hi);
                let (u, v) = p.project(c, s, mid, z);
                if m.free(u, v) > 0 {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            return 0.5 * (lo + hi);
        }
        t0 = t1;
        d0 = d1;
    }
    t_stop
}

struct Setup {
    views: Vec<ViewProj>,
    thetas: Vec<f64>,
    zs: Vec<f64>,
    t_max: f64,
    px: f64,
}

fn section_radii(
    masks: &[Traced],
    setup: &Setup,
    phis: &[f64],
    sigma: f64,
    rule: SectionRule,
) -> Vec<Vec<f64>> {
    let k = masks.len();
    phis.par_iter()
        .map(|&phi| {
            // cos/sin of φ + σθ_v per view, shared by every row.
            let cs: Vec<(f64, f64)> = (0..k)
                .map(|v| {
                    let ang = phi + sigma * setup.thetas[v];
                    (ang.cos(), ang.sin())
                })
                .collect();
            // The view whose section plane holds φ (its image-up half), checked first.
            let own = (0..k)
                .min_by(|&a, &b| cs[a].0.total_cmp(&cs[b].0))
                .unwrap_or(0);
            // Every row meets the views in the same order with the same running bound as a
            // row-by-row loop would; views outside, rows inside, so one view's distance map
            // stays in cache while all rows cross it.
            let mut radii = vec![setup.t_max; setup.zs.len()];
            let mut alive = vec![true; setup.zs.len()];
            for v in std::iter::once(own).chain((0..k).filter(|&v| v != own)) {
                let p = &setup.views[v];
                let (c, s) = cs[v];
                for ((t, live), &z) in radii.iter_mut().zip(alive.iter_mut()).zip(&setup.zs) {
                    if !*live {
                        continue;
                    }
                    let (u, vv) = p.project(c, s, 0.0, z);
                    if masks[v].free(u, vv) == 0 {
                        *t = 0.0;
                        *live = false;
                        continue;
                    }
                    *t = exit_in_view(&masks[v], p, c, s, z, *t, setup.px);
                }
                if rule == SectionRule::SectionView {
                    break;
                }
            }
            radii
        })
        .collect()
}

/// Meshes radii `r[i][j]` (direction φ_i, row z_j) into a closed surface: side quads split along
/// the shorter diagonal, pole fans half a row beyond the first and last non-empty rows, faces
/// turned outward by the signed volume, degenerate faces dropped, vertices welded.
pub fn mesh_sections(phis: &[f64], zs: &[f64], radii: &[Vec<f64>]) -> Result<TriangleMesh> {
    let n = phis.len();
    let active: Vec<usize> = (0..zs.len())
        .filter(|&j| radii.iter().any(|r| r.get(j).copied().unwrap_or(0.0) > 0.0))
        .collect();
    let (Some(&j0), Some(&j1)) = (active.first(), active.last()) else {
        return Err(Error::InvalidInput("empty silhouettes: no section".into()));
    };
    if n < 3 {
        return Err(Error::InvalidParameter(format!("{n} section directions")));
    }
    let dz = if zs.len() > 1 { zs[1] - zs[0] } else { 0.0 };
    let rows: Vec<usize> = (j0..=j1).collect();
    let mut vertices = Vec::with_capacity(n * rows.len() + 2);
    for &j in &rows {
        for (i, &phi) in phis.iter().enumerate() {
            let r = radii[i][j];
            vertices.push([r * phi.cos() + 0.0, r * phi.sin() + 0.0, zs[j]]);
        }
    }
    let p0 = vertices.len() as u32;
    vertices.push([0.0, 0.0, zs[j0] - 0.5 * dz]);
    let p1 = vertices.len() as u32;
    vertices.push([0.0, 0.0, zs[j1] + 0.5 * dz]);
    let id = |i: usize, row: usize| (row * n + i % n) as u32;
    let d2 = |a: u32, b: u32| {
        let (p, q) = (vertices[a as usize], vertices[b as usize]);
        (0..3).map(|k| (p[k] - q[k]).powi(2)).sum::<f64>()
    };
    let mut faces = Vec::with_capacity(2 * n * rows.len());
    for row in 0..rows.len().saturating_sub(1) {
        for i in 0..n {
            let (a, b, c, d) = (
                id(i, row),
                id(i + 1, row),
                id(i + 1, row + 1),
                id(i, row + 1),
            );
            if d2(a, c) <= d2(b, d) {
                faces.push([a, b, c]);
                faces.push([a, c, d]);
            } else {
                faces.push([a, b, d]);
                faces.push([b, c, d]);
            }
        }
    }
    let last = rows.len() - 1;
    for i in 0..n {
        faces.push([p0, id(i + 1, 0), id(i, 0)]);
        faces.push([p1, id(i, last), id(i + 1, last)]);
    }
    let mut mesh = TriangleMesh {
        vertices,
        faces,
        vertex_normals: None,
        vertex_colors: None,
    };
    if mesh.volume() < 0.0 {
        for f in &mut mesh.faces {
            f.swap(1, 2);
        }
    }
    let (mut welded, _) = mesh.welded_by_position();
    let v = &welded.vertices;
    welded.faces.retain(|f| {
        let [a, b, c] = f.map(|i| v[i as usize]);
        let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let w = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
        let nx = u[1] * w[2] - u[2] * w[1];
        let ny = u[2] * w[0] - u[0] * w[2];
        let nz = u[0] * w[1] - u[1] * w[0];
        nx * nx + ny * ny + nz * nz > 0.0
    });
    Ok(welded)
}

/// The edge-section path from masks (one per view, view k turned by k·step): axis, sections,
/// Cartesian vertices, direct meshing.
pub fn reconstruct_edge_sections(masks: &[Mask], p: &SectionParams) -> Result<SectionResult> {
    let k = masks.len();
    if k < 3 {
        return Err(Error::InvalidInput(format!("{k} silhouettes (need ≥ 3)")));
    }
    let (w, h) = (masks[0].width, masks[0].height);
    if masks.iter().any(|m| m.width != w || m.height != h) {
        return Err(Error::InvalidInput("silhouettes of different sizes".into()));
    }
    if ((k as f64) * p.step_deg - 360.0).abs() > 1e-6 {
        return Err(Error::InvalidParameter(format!(
            "{k} views × {}° is not a full turn",
            p.step_deg
        )));
    }
    if p.rows < 3 || p.directions_per_view == 0 {
        return Err(Error::InvalidParameter(format!(
            "rows = {}, directions per view = {}",
            p.rows, p.directions_per_view
        )));
    }
    let (found_row, tilt) = find_axis_row(masks)?;
    let axis_row = p.axis_row.unwrap_or(found_row);
    let u0 = p.axis_col.unwrap_or((w as f64 - 1.0) / 2.0);
    let px = axis_scale(p.camera);
    // z range: the columns holding foreground in any view, one pixel of margin.
    let (mut x1, mut x2) = (usize::MAX, 0usize);
    for (a, b, _, _) in masks
        .par_iter()
        .filter_map(Mask::foreground_box)
        .collect::<Vec<_>>()
    {
        x1 = x1.min(a);
        x2 = x2.max(b);
    }
    if x1 > x2 {
        return Err(Error::InvalidInput("empty silhouettes".into()));
    }
    // In perspective the nearest object points project further out: widen by 20 %.
    let z_of = |x: f64| (x - u0) * px;
    let (za, zb) = (z_of(x1 as f64 - 1.0), z_of(x2 as f64 + 1.0));
    let (za, zb) = match p.camera {
        SectionCamera::Orthographic { .. } => (za, zb),
        SectionCamera::Perspective { .. } => (za.min(za * 1.2), zb.max(zb * 1.2)),
    };
    let zs: Vec<f64> = (0..p.rows)
        .map(|j| za + (zb - za) * j as f64 / (p.rows - 1) as f64)
        .collect();
    let t_max = (h.max(w) as f64) * px;
    let thetas: Vec<f64> = (0..k)
        .map(|i| (i as f64 * p.step_deg).to_radians())
        .collect();
    let views = (0..k)
        .map(|_| ViewProj {
            u0,
            v0: axis_row,
            camera: p.camera,
        })
        .collect();
    let setup = Setup {
        views,
        thetas,
        zs,
        t_max,
        px,
    };
    // An empty mask (the z range above needs foreground in one view only) is an empty box:
    // background everywhere.
    let traced: Vec<Traced> = masks
        .par_iter()
        .map(|m| {
            Traced::new(m).unwrap_or(Traced {
                x0: 0,
                y0: 0,
                cw: 0,
                ch: 0,
                dist: Vec::new(),
            })
        })
        .collect();
    let nd = k * p.directions_per_view;
    let step = p.step_deg.to_radians() / p.directions_per_view as f64;
    let run = |sigma: f64| {
        // Direction i: the image-up half of view i/n's section plane (−x_world), then between.
        let phis: Vec<f64> = (0..nd)
            .map(|i| std::f64::consts::PI - sigma * step * i as f64)
            .collect();
        let radii = section_radii(&traced, &setup, &phis, sigma, p.rule);
        (phis, radii)
    };
    let area_of = |radii: &[Vec<f64>]| -> f64 { radii.iter().flatten().map(|r| r * r).sum() };
    let (direction, (phis, radii)) = match p.direction {
        Some(s) => (s.signum(), run(s.signum())),
        None => {
            let a = run(1.0);
            let b = run(-1.0);
            if area_of(&b.1) > area_of(&a.1) * (1.0 + 1e-9) {
                (-1.0, b)
            } else {
                (1.0, a)
            }
        }
    };
    let mesh = mesh_sections(&phis, &setup.zs, &radii)?;
    Ok(SectionResult {
        mesh,
        axis_row,
        axis_tilt: tilt,
        direction,
        phis,
        zs: setup.zs,
        radii,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Orthographic silhouettes of a cylinder of radius R (pixels) along the axis: every view
    /// is the same rectangle. Seed 000's rule at one direction per view gives the inscribed
    /// 36-gon, volume πR²h·K·sin(2π/K)/(2π) (§12.3 oracle).
    #[test]
    fn cylinder_section_view_volume_is_the_inscribed_polygon() {
        let (w, h) = (200usize, 160usize);
        let (r, axis, x0, x1) = (40.0, 79.5, 50usize, 149usize);
        let mut m = Mask::new(w, h);
        for y in 0..h {
            for x in x0..=x1 {
                m.data[y * w + x] = (y as f64 - axis).abs() <= r;
            }
        }
        let masks = vec![m; 36];
        let p = SectionParams {
            direction: Some(1.0),
            directions_per_view: 1,
            rule: SectionRule::SectionView,
            rows: 101,
            ..SectionParams::default()
        };
        let res = reconstruct_edge_sections(&masks, &p).unwrap();
        assert!((res.axis_row - axis).abs() < 1e-9, "{}", res.axis_row);
        assert!(res.mesh.topology().is_watertight());
        assert_eq!(res.mesh.topology().euler_characteristic(), 2);
        // Rows 40..=119 are foreground: their outer pixel edges lie r = 40 from the axis row.
        let rr = r;
        let active: Vec<f64> = res
            .zs
            .iter()
            .enumerate()
            .filter(|(j, _)| res.radii[0][*j] > 0.0)
            .map(|(_, z)| *z)
            .collect();
        let dz = res.zs[1] - res.zs[0];
        let len = active.last().unwrap() - active.first().unwrap();
        let k = 36.0;
        let polygon = rr * rr * k * (2.0 * std::f64::consts::PI / k).sin() / 2.0;
        // Side between the first and last rows plus the two cones of height dz/2.
        let expected = polygon * len + 2.0 * polygon * dz / 2.0 / 3.0;
        let v = res.mesh.volume();
        assert!((v - expected).abs() / expected < 2e-3, "{v} vs {expected}");
    }
}
