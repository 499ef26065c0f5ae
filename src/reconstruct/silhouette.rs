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
    let h = if d <= 0.0 {
        0.0
    } else if max == r {
        60.0 * ((g - b) / d).rem_euclid(6.0)
    } else if max == g {
        60.0 * ((b - r) / d + 2.0)
    } else {
        60.0 * ((r - g) / d + 4.0)
    };
    let s = if max <= 0.0 { 0.0 } else { d / max };
    (h, s, max)
}

fn hsv_of(rgb: &[u8], i: usize) -> (f64, f64, f64) {
    let c = |k: usize| f64::from(rgb.get(3 * i + k).copied().unwrap_or(0)) / 255.0;
    rgb_to_hsv(c(0), c(1), c(2))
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
    for (i, m) in mask.data.iter_mut().enumerate() {
        let (h, s, v) = hsv_of(rgb, i);
        let dh = (h - hue).rem_euclid(360.0);
        let dh = dh.min(360.0 - dh);
        let background = dh <= p.hue_tol_deg && s >= p.s_min && v >= p.v_min;
        *m = !background;
    }
    if p.clean {
        mask = clean_cropped(&mask);
    }
    Ok(Silhouette {
        mask,
        hue_deg: hue,
        dark_v_max: None,
    })
}

/// 3×3 dilation or erosion, separable (1×3 then 3×1). Outside the image counts as background
/// for dilation and as foreground for erosion, so the frame edge does not eat the object.
fn morph(m: &Mask, dilate: bool) -> Mask {
    let (w, h) = (m.width, m.height);
    let pad = !dilate;
    let op = |a: bool, b: bool, c: bool| if dilate { a | b | c } else { a & b & c };
    let mut tmp = vec![false; w * h];
    for y in 0..h {
        let row = &m.data[y * w..(y + 1) * w];
        let out = &mut tmp[y * w..(y + 1) * w];
        for x in 0..w {
            let l = if x > 0 { row[x - 1] } else { pad };
            let r = if x + 1 < w { row[x + 1] } else { pad };
            out[x] = op(l, row[x], r);
        }
    }
    let mut data = vec![false; w * h];
    for y in 0..h {
        for x in 0..w {
            let u = if y > 0 { tmp[(y - 1) * w + x] } else { pad };
            let d = if y + 1 < h { tmp[(y + 1) * w + x] } else { pad };
            data[y * w + x] = op(u, tmp[y * w + x], d);
        }
    }
    Mask {
        width: w,
        height: h,
        data,
    }
}

/// [`clean_mask`] on the bounding box of the foreground plus a 3-pixel margin (the result is the
/// same: the margin is background, so no operation reaches past it), pasted back.
fn clean_cropped(m: &Mask) -> Mask {
    let (w, h) = (m.width, m.height);
    let (mut x0, mut x1, mut y0, mut y1) = (usize::MAX, 0usize, usize::MAX, 0usize);
    for y in 0..h {
        let row = &m.data[y * w..(y + 1) * w];
        if let Some(a) = row.iter().position(|&b| b) {
            let b = row.iter().rposition(|&b| b).unwrap_or(a);
            x0 = x0.min(a);
            x1 = x1.max(b);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
    }
    if x0 > x1 {
        return m.clone();
    }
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
    let opened = morph(&morph(m, false), true);
    let closed = morph(&morph(&opened, true), false);
    fill_holes(&largest_component(&closed))
}

/// Keeps the largest 8-connected foreground component.
pub fn largest_component(m: &Mask) -> Mask {
    let (w, h) = (m.width, m.height);
    let mut label = vec![0u32; w * h];
    let mut best = (0usize, 0u32);
    let mut next = 0u32;
    let mut stack = Vec::new();
    for start in 0..w * h {
        if !m.data[start] || label[start] != 0 {
            continue;
        }
        next += 1;
        label[start] = next;
        stack.push(start);
        let mut size = 0usize;
        while let Some(i) = stack.pop() {
            size += 1;
            let (x, y) = ((i % w) as i64, (i / w) as i64);
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let (nx, ny) = (x + dx, y + dy);
                    if m.get(nx, ny) {
                        let j = ny as usize * w + nx as usize;
                        if label[j] == 0 {
                            label[j] = next;
                            stack.push(j);
                        }
                    }
                }
            }
        }
        if size > best.0 {
            best = (size, next);
        }
    }
    Mask {
        width: w,
        height: h,
        data: label.iter().map(|&l| l != 0 && l == best.1).collect(),
    }
}

/// Fills background regions not 4-connected to the image border.
pub fn fill_holes(m: &Mask) -> Mask {
    let (w, h) = (m.width, m.height);
    let mut outside = vec![false; w * h];
    let mut stack = Vec::new();
    for y in 0..h {
        for x in 0..w {
            if (x == 0 || y == 0 || x + 1 == w || y + 1 == h) && !m.data[y * w + x] {
                outside[y * w + x] = true;
                stack.push(y * w + x);
            }
        }
    }
    while let Some(i) = stack.pop() {
        let (x, y) = ((i % w) as i64, (i / w) as i64);
        for (dx, dy) in [(1, 0), (-1, 0), (0, 1), (0, -1)] {
            let (nx, ny) = (x + dx, y + dy);
            if nx >= 0 && ny >= 0 && nx < w as i64 && ny < h as i64 {
                let j = ny as usize * w + nx as usize;
                if !m.data[j] && !outside[j] {
                    outside[j] = true;
                    stack.push(j);
                }
            }
        }
    }
    Mask {
        width: w,
        height: h,
        data: outside.iter().map(|&o| !o).collect(),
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
