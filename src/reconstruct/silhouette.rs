//! Silhouettes from chroma-key photographs (ALGORITHMS.md §12.3 steps 1–2): an HSV key whose
//! background hue is estimated from the image border, a morphological clean-up, the largest
//! 8-connected component with its holes filled, and the contour by the 3×3 edge kernel
//! K = [[−1,−1,−1], [−1,8,−1], [−1,−1,−1]].

use crate::error::{Error, Result};

/// A binary image, row-major, `true` = foreground (the object).
#[derive(Debug, Clone, PartialEq)]
pub struct Mask {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `width × height` flags, row-major.
    pub data: Vec<bool>,
}

impl Mask {
    /// An all-background mask.
    pub fn new(width: usize, height: usize) -> Mask {
        Mask {
            width,
            height,
            data: vec![false; width * height],
        }
    }

    /// Bounding box of the foreground, (x0, x1, y0, y1) inclusive; `None` for an empty mask.
    /// Lets the key clean-up and the section march work on the object's box only.
    pub fn foreground_box(&self) -> Option<(usize, usize, usize, usize)> {
        let w = self.width;
        if w == 0 {
            return None;
        }
        let (mut x0, mut x1, mut y0, mut y1) = (usize::MAX, 0usize, usize::MAX, 0usize);
        for (y, row) in self.data.chunks_exact(w).enumerate() {
            if let Some(a) = row.iter().position(|&b| b) {
                let b = row.iter().rposition(|&b| b).unwrap_or(a);
                x0 = x0.min(a);
                x1 = x1.max(b);
                y0 = y0.min(y);
                y1 = y1.max(y);
            }
        }
        (x0 <= x1).then_some((x0, x1, y0, y1))
    }

    /// The flag at integer pixel (x, y); outside the image is background.
    #[inline]
    pub fn get(&self, x: i64, y: i64) -> bool {
        if x < 0 || y < 0 || x >= self.width as i64 || y >= self.height as i64 {
            return false;
        }
        self.data[y as usize * self.width + x as usize]
    }

    /// The flag of the pixel whose centre is nearest to (u, v) (pixel centres at integers).
    #[inline]
    pub fn at(&self, u: f64, v: f64) -> bool {
        if !(u > -0.5 && v > -0.5) {
            return false;
        }
        self.get((u + 0.5) as i64, (v + 0.5) as i64)
    }

    /// Number of foreground pixels.
    pub fn count(&self) -> usize {
        self.data.iter().filter(|&&b| b).count()
    }

    /// Intersection over union with another mask of the same size (1 when both are empty).
    pub fn iou(&self, other: &Mask) -> f64 {
        let (mut i, mut u) = (0usize, 0usize);
        for (a, b) in self.data.iter().zip(&other.data) {
            i += usize::from(*a && *b);
            u += usize::from(*a || *b);
        }
        if u == 0 { 1.0 } else { i as f64 / u as f64 }
    }
}

/// Chroma-key parameters. `Default` is the green-screen set of §12.3 with the hue estimated.
#[derive(Debug, Clone, PartialEq)]
pub struct KeyParams {
    /// Background hue in degrees; `None` = estimated from the image border.
    pub hue_deg: Option<f64>,
    /// Half-width of the background hue band, degrees (25).
    pub hue_tol_deg: f64,
    /// Minimum saturation of a background pixel (0.25).
    pub s_min: f64,
    /// Minimum value of a background pixel (0.15).
    pub v_min: f64,
    /// Width of the border frame sampled to estimate the background, pixels (4).
    pub border: usize,
    /// Morphological clean-up (3×3 opening then closing) and largest component + hole fill.
    pub clean: bool,
    /// When the border is not a saturated screen but a dark one (median value below 0.2), key
    /// by value instead: background iff V ≤ max(`dark_floor`, 3 × the border's 95th-percentile
    /// value). 0.12 by default.
    pub dark_floor: f64,
}

impl Default for KeyParams {
    fn default() -> Self {
        KeyParams {
            hue_deg: None,
            hue_tol_deg: 25.0,
            s_min: 0.25,
            v_min: 0.15,
            border: 4,
            clean: true,
            dark_floor: 0.12,
        }
    }
}

/// A keyed silhouette and the background it was keyed against.
#[derive(Debug, Clone, PartialEq)]
pub struct Silhouette {
    /// Foreground mask.
    pub mask: Mask,
    /// Background hue used, degrees (NaN for a dark screen).
    pub hue_deg: f64,
    /// Value threshold used for a dark screen (`None` for a chroma key).
    pub dark_v_max: Option<f64>,
}

/// Value threshold for a dark (black) screen, or `None` when the border is not dark.
fn dark_threshold(rgb: &[u8], width: usize, height: usize, p: &KeyParams) -> Option<f64> {
    let b = p.border.max(1).min(width / 2).min(height / 2).max(1);
    let mut vs = Vec::new();
    for y in 0..height {
        for x in 0..width {
            if x >= b && x + b < width && y >= b && y + b < height {
                continue;
            }
            vs.push(hsv_of(rgb, y * width + x).2);
        }
    }
    vs.sort_by(f64::total_cmp);
    let med = *vs.get(vs.len() / 2)?;
    let p95 = *vs.get((vs.len() * 95 / 100).min(vs.len() - 1))?;
    (med < 0.2).then(|| p.dark_floor.max(3.0 * p95))
}

/// HSV of an RGB triple in [0, 1]: hue in degrees [0, 360), saturation and value in [0, 1].
pub fn rgb_to_hsv(r: f64, g: f64, b: f64) -> (f64, f64, f64) {
    let max = r.max(g).max(b);
    let min = r.min(g).min(b);
    let d = max - min;
    (
        hue_of(r, g, b, max, d),
        if max <= 0.0 { 0.0 } else { d / max },
        max,
    )
}

/// The hue of [`rgb_to_hsv`] given the maximum and the range `d = max − min`. With max = r,
/// |g − b| ≤ d, so (g − b)/d lies in [−1, 1] and `rem_euclid(6)` is one conditional add: the
/// same value (up to the sign of zero) without the `fmod` call.
#[inline]
fn hue_of(r: f64, g: f64, b: f64, max: f64, d: f64) -> f64 {
    if d <= 0.0 {
        0.0
    } else if max == r {
        let x = (g - b) / d;
        60.0 * (x + if x < 0.0 { 6.0 } else { 0.0 })
    } else if max == g {
        60.0 * ((b - r) / d + 2.0)
    } else {
        60.0 * ((r - g) / d + 4.0)
    }
}

/// `c / 255` for every byte, the exact values [`rgb_to_hsv`] sees.
fn unit_table() -> [f64; 256] {
    std::array::from_fn(|c| c as f64 / 255.0)
}

fn hsv_of(rgb: &[u8], i: usize) -> (f64, f64, f64) {
    let c = |k: usize| f64::from(rgb.get(3 * i + k).copied().unwrap_or(0)) / 255.0;
    rgb_to_hsv(c(0), c(1), c(2))
}

/// Hue distance on the circle, degrees in [0, 180]: `rem_euclid(360)` of the difference, by
/// one conditional add when it lies in (−360, 360) (the same value up to the sign of zero, no
/// `fmod` call).
#[inline]
fn hue_distance(h: f64, hue: f64) -> f64 {
    let x = h - hue;
    // A select, not a branch: x < 0 is a coin toss on a noisy screen around its mean hue.
    let y = x + if x < 0.0 { 360.0 } else { 0.0 };
    let dh = if (0.0..360.0).contains(&y) {
        y
    } else {
        x.rem_euclid(360.0)
    };
    dh.min(360.0 - dh)
}

/// For each maximum byte M, the largest minimum byte m with saturation (M − m)/M ≥ `s_min`
/// computed exactly as [`rgb_to_hsv`] does (−1 when none). The saturation falls as m grows
/// with M fixed, so a binary search finds it: a pixel passes iff min ≤ table[max].
fn saturation_limits(unit: &[f64; 256], s_min: f64) -> [i16; 256] {
    let ok = |mx: usize, mn: usize| {
        let (max, min) = (unit[mx], unit[mn]);
        let s = if max <= 0.0 { 0.0 } else { (max - min) / max };
        s >= s_min
    };
    std::array::from_fn(|mx| {
        // Invariant: ok(mx, m) for m < lo, !ok(mx, m) for m ≥ hi.
        let (mut lo, mut hi) = (0usize, mx + 1);
        while lo < hi {
            let mid = (lo + hi) / 2;
            if ok(mx, mid) {
                lo = mid + 1;
            } else {
                hi = mid;
            }
        }
        lo as i16 - 1
    })
}

/// Per-pixel chroma key: `true` (foreground) unless the pixel's hue is within `tol` of `hue`
/// with saturation ≥ `s_min` and value ≥ `v_min`. The same decision as [`rgb_to_hsv`] on every
/// pixel, but the value and saturation tests are byte comparisons against exact tables, so the
/// hue (one division) is computed only for saturated, bright pixels.
fn chroma_key(rgb: &[u8], out: &mut [bool], hue: f64, p: &KeyParams) {
    let unit = unit_table();
    let sat = saturation_limits(&unit, p.s_min);
    let v_ok: [bool; 256] = std::array::from_fn(|c| unit[c] >= p.v_min);
    for (px, m) in rgb.chunks_exact(3).zip(out.iter_mut()) {
        let (r8, g8, b8) = (px[0], px[1], px[2]);
        let mx = r8.max(g8).max(b8);
        let mn = r8.min(g8).min(b8);
        let background = v_ok[mx as usize] && i16::from(mn) <= sat[mx as usize] && {
            let (r, g, b) = (unit[r8 as usize], unit[g8 as usize], unit[b8 as usize]);
            let (max, min) = (unit[mx as usize], unit[mn as usize]);
            hue_distance(hue_of(r, g, b, max, max - min), hue) <= p.hue_tol_deg
        };
        *m = !background;
    }
}

/// Estimates the background hue as the circular mean of the saturated pixels of the image
/// border (the screen fills the frame edge in a turntable set-up). Errors if the border holds
/// no saturated pixel (no chroma-key screen to estimate).
pub fn estimate_background_hue(
    rgb: &[u8],
    width: usize,
    height: usize,
    p: &KeyParams,
) -> Result<f64> {
    let b = p.border.max(1).min(width / 2).min(height / 2).max(1);
    let (mut sx, mut sy, mut n) = (0.0, 0.0, 0usize);
    for y in 0..height {
        for x in 0..width {
            if x >= b && x + b < width && y >= b && y + b < height {
                continue;
            }
            let (h, s, v) = hsv_of(rgb, y * width + x);
            if s >= p.s_min && v >= p.v_min {
                let a = h.to_radians();
                sx += a.cos();
                sy += a.sin();
                n += 1;
            }
        }
    }
    if n == 0 {
        return Err(Error::InvalidInput(
            "no saturated background on the image border: not a chroma-key photograph".into(),
        ));
    }
    Ok(sy.atan2(sx).to_degrees().rem_euclid(360.0))
}

/// Keys an 8-bit RGB image (row-major, `width × height × 3` bytes) against its chroma-key
/// background; a border that is dark rather than saturated (a black screen) is keyed by value.
pub fn key_image(rgb: &[u8], width: usize, height: usize, p: &KeyParams) -> Result<Silhouette> {
    if width == 0 || height == 0 || rgb.len() != width * height * 3 {
        return Err(Error::InvalidInput(format!(
            "image buffer of {} bytes for {width}×{height} RGB",
            rgb.len()
        )));
    }
    let hue = match p.hue_deg {
        Some(h) => h,
        None => match estimate_background_hue(rgb, width, height, p) {
            Ok(h) => h,
            Err(e) => {
                let Some(vmax) = dark_threshold(rgb, width, height, p) else {
                    return Err(e);
                };
                let mut mask = Mask::new(width, height);
                for (i, m) in mask.data.iter_mut().enumerate() {
                    *m = hsv_of(rgb, i).2 > vmax;
                }
                if p.clean {
                    mask = clean_cropped(&mask);
                }
                return Ok(Silhouette {
                    mask,
                    hue_deg: f64::NAN,
                    dark_v_max: Some(vmax),
                });
            }
        },
    };
    let mut mask = Mask::new(width, height);
    chroma_key(rgb, &mut mask.data, hue, p);
    if p.clean {
        mask = clean_cropped(&mask);
    }
    Ok(Silhouette {
        mask,
        hue_deg: hue,
        dark_v_max: None,
    })
}

/// 3×3 dilation (`DILATE`) or erosion, separable (1×3 then 3×1). Outside the image counts as
/// background for dilation and as foreground for erosion, so the frame edge does not eat the
/// object.
fn morph<const DILATE: bool>(m: &Mask) -> Mask {
    let (w, h) = (m.width, m.height);
    if w == 0 || h == 0 {
        return m.clone();
    }
    let pad = !DILATE;
    let op = |a: bool, b: bool, c: bool| if DILATE { a | b | c } else { a & b & c };
    let mut tmp = vec![false; w * h];
    for (row, out) in m.data.chunks_exact(w).zip(tmp.chunks_exact_mut(w)) {
        if w == 1 {
            out[0] = op(pad, row[0], pad);
            continue;
        }
        out[0] = op(pad, row[0], row[1]);
        for (o, t) in out[1..w - 1].iter_mut().zip(row.windows(3)) {
            *o = op(t[0], t[1], t[2]);
        }
        out[w - 1] = op(row[w - 2], row[w - 1], pad);
    }
    let pad_row = vec![pad; w];
    let mut data = vec![false; w * h];
    for (y, out) in data.chunks_exact_mut(w).enumerate() {
        let up = if y > 0 {
            &tmp[(y - 1) * w..y * w]
        } else {
            &pad_row[..]
        };
        let down = if y + 1 < h {
            &tmp[(y + 1) * w..(y + 2) * w]
        } else {
            &pad_row[..]
        };
        let mid = &tmp[y * w..(y + 1) * w];
        for (((o, &u), &c), &d) in out.iter_mut().zip(up).zip(mid).zip(down) {
            *o = op(u, c, d);
        }
    }
    Mask {
        width: w,
        height: h,
        data,
    }
}

/// The mask on a grid with a one-pixel background frame (`(w + 2) × (h + 2)`), so that a
/// flood fill reaches every neighbour by a fixed index offset without bounds checks.
fn padded(m: &Mask) -> Vec<bool> {
    let pw = m.width + 2;
    let mut g = vec![false; pw * (m.height + 2)];
    if m.width > 0 {
        for (y, row) in m.data.chunks_exact(m.width).enumerate() {
            let o = (y + 1) * pw + 1;
            g[o..o + m.width].copy_from_slice(row);
        }
    }
    g
}

/// [`clean_mask`] on the bounding box of the foreground plus a 3-pixel margin (the result is the
/// same: the margin is background, so no operation reaches past it), pasted back.
fn clean_cropped(m: &Mask) -> Mask {
    let (w, h) = (m.width, m.height);
    let Some((x0, x1, y0, y1)) = m.foreground_box() else {
        return m.clone();
    };
    let margin = 3;
    if x0 < margin || y0 < margin || x1 + margin >= w || y1 + margin >= h {
        return clean_mask(m);
    }
    let (cx0, cy0) = (x0 - margin, y0 - margin);
    let (cw, ch) = (x1 + margin + 1 - cx0, y1 + margin + 1 - cy0);
    let mut crop = Mask::new(cw, ch);
    for y in 0..ch {
        let src = (cy0 + y) * w + cx0;
        crop.data[y * cw..(y + 1) * cw].copy_from_slice(&m.data[src..src + cw]);
    }
    let cleaned = clean_mask(&crop);
    let mut out = Mask::new(w, h);
    for y in 0..ch {
        let dst = (cy0 + y) * w + cx0;
        out.data[dst..dst + cw].copy_from_slice(&cleaned.data[y * cw..(y + 1) * cw]);
    }
    out
}

/// 3×3 opening then closing, the largest 8-connected foreground component, holes filled.
pub fn clean_mask(m: &Mask) -> Mask {
    let opened = morph::<true>(&morph::<false>(m));
    let closed = morph::<false>(&morph::<true>(&opened));
    fill_holes(&largest_component(&closed))
}

/// Keeps the largest 8-connected foreground component (the first in row-major order on a tie).
pub fn largest_component(m: &Mask) -> Mask {
    let (w, h) = (m.width, m.height);
    let pw = w + 2;
    let fg = padded(m);
    let offsets = [
        -(pw as isize) - 1,
        -(pw as isize),
        -(pw as isize) + 1,
        -1,
        1,
        pw as isize - 1,
        pw as isize,
        pw as isize + 1,
    ];
    let mut label = vec![0u32; fg.len()];
    let mut best = (0usize, 0u32);
    let mut next = 0u32;
    let mut stack = Vec::new();
    for y in 1..=h {
        for start in y * pw + 1..y * pw + 1 + w {
            if !fg[start] || label[start] != 0 {
                continue;
            }
            next += 1;
            label[start] = next;
            stack.push(start);
            let mut size = 0usize;
            while let Some(i) = stack.pop() {
                size += 1;
                for o in offsets {
                    // The frame is background, so i + o stays on the padded grid.
                    let j = i.wrapping_add_signed(o);
                    if fg[j] && label[j] == 0 {
                        label[j] = next;
                        stack.push(j);
                    }
                }
            }
            if size > best.0 {
                best = (size, next);
            }
        }
    }
    let mut data = vec![false; w * h];
    if w > 0 {
        for (y, row) in data.chunks_exact_mut(w).enumerate() {
            let o = (y + 1) * pw + 1;
            for (d, &l) in row.iter_mut().zip(&label[o..o + w]) {
                *d = l != 0 && l == best.1;
            }
        }
    }
    Mask {
        width: w,
        height: h,
        data,
    }
}

/// Fills background regions not 4-connected to the image border.
pub fn fill_holes(m: &Mask) -> Mask {
    let (w, h) = (m.width, m.height);
    let pw = w + 2;
    let fg = padded(m);
    // The background frame is 4-connected and touches every border pixel, so flooding the
    // background from it reaches exactly what a flood from the border background reaches.
    let mut outside = vec![false; fg.len()];
    outside[0] = true;
    let mut stack = vec![0usize];
    let n = fg.len();
    while let Some(i) = stack.pop() {
        let (x, y) = (i % pw, i / pw);
        let mut visit = |j: usize| {
            if !fg[j] && !outside[j] {
                outside[j] = true;
                stack.push(j);
            }
        };
        if x > 0 {
            visit(i - 1);
        }
        if x + 1 < pw {
            visit(i + 1);
        }
        if y > 0 {
            visit(i - pw);
        }
        if i + pw < n {
            visit(i + pw);
        }
    }
    let mut data = vec![false; w * h];
    if w > 0 {
        for (y, row) in data.chunks_exact_mut(w).enumerate() {
            let o = (y + 1) * pw + 1;
            for (d, &out) in row.iter_mut().zip(&outside[o..o + w]) {
                *d = !out;
            }
        }
    }
    Mask {
        width: w,
        height: h,
        data,
    }
}

/// Contour pixels by the 3×3 kernel K (8 at the centre, −1 around): a foreground pixel is an
/// edge iff (K∗M) > 0, i.e. at least one of its 8 neighbours is background (outside the image
/// counts as background).
pub fn edge_pixels(m: &Mask) -> Mask {
    let mut out = Mask::new(m.width, m.height);
    for y in 0..m.height as i64 {
        for x in 0..m.width as i64 {
            if !m.get(x, y) {
                continue;
            }
            let mut conv = 8i32;
            for dy in -1..=1 {
                for dx in -1..=1 {
                    if (dx, dy) != (0, 0) {
                        conv -= i32::from(m.get(x + dx, y + dy));
                    }
                }
            }
            out.data[y as usize * m.width + x as usize] = conv > 0;
        }
    }
    out
}
