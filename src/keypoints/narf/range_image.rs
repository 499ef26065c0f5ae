//! Planar (pinhole) range images, as PCL's `RangeImagePlanar` (ALGORITHMS.md §4.1.1).
//!
//! The sensor sits at the origin and looks along +z (camera frame: x right, y down). Pixel
//! (u, v) of a depth image holds z; its 3-D point is x = (u − cx)·z/fx, y = (v − cy)·z/fy, and
//! its range is the point's norm. Pixels without a return are *unobserved* (range −∞); PCL's
//! "max range" pixels (+∞) are supported by the border extractor but never produced here, since
//! `setUnseenToMaxRange` is off in the tutorial and in the oracle. Values are f32, as in PCL.

use crate::error::{Error, Result};

/// Pinhole intrinsics of a `width × height` depth image (pixels; principal point in pixels).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PinholeIntrinsics {
    /// Pixels per row.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
}

impl PinholeIntrinsics {
    /// Kinect v1 defaults of the PCL tutorial: 640 × 480, f = 525, centre (319.5, 239.5).
    pub fn kinect() -> Self {
        PinholeIntrinsics {
            width: 640,
            height: 480,
            fx: 525.0,
            fy: 525.0,
            cx: 319.5,
            cy: 239.5,
        }
    }

    fn validate(&self) -> Result<()> {
        let ok = self.width > 0
            && self.height > 0
            && self.fx.is_finite()
            && self.fy.is_finite()
            && self.fx > 0.0
            && self.fy > 0.0
            && self.cx.is_finite()
            && self.cy.is_finite();
        if ok && self.width.checked_mul(self.height).is_some() {
            Ok(())
        } else {
            Err(Error::InvalidParameter(format!(
                "range image: invalid pinhole intrinsics {self:?}"
            )))
        }
    }
}

/// A planar range image: one 3-D point and range per pixel, row-major (index = v·width + u).
#[derive(Debug, Clone, PartialEq)]
pub struct RangeImage {
    width: usize,
    height: usize,
    points: Vec<[f32; 3]>,
    ranges: Vec<f32>,
    fx_inv: f32,
    fy_inv: f32,
    cx: f32,
    cy: f32,
}

impl RangeImage {
    /// PCL `RangeImagePlanar::setDepthImage`: `depth[v·width + u]` is z in metres; NaN, ±∞ or
    /// ≤ 0 means no return.
    pub fn from_depth(depth: &[f32], intr: &PinholeIntrinsics) -> Result<Self> {
        intr.validate()?;
        let n = intr.width * intr.height;
        if depth.len() != n {
            return Err(Error::InvalidInput(format!(
                "range image: depth has {} values for {}×{} pixels",
                depth.len(),
                intr.width,
                intr.height
            )));
        }
        let mut img = Self::empty(intr);
        let (cx, cy, fxi, fyi) = (img.cx, img.cy, img.fx_inv, img.fy_inv);
        for (i, &z) in depth.iter().enumerate() {
            if !(z.is_finite() && z > 0.0) {
                continue;
            }
            let (u, v) = ((i % intr.width) as f32, (i / intr.width) as f32);
            let p = [(u - cx) * z * fxi, (v - cy) * z * fyi, z];
            img.points[i] = p;
            img.ranges[i] = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
        }
        Ok(img)
    }

    /// Projects points (camera frame, sensor at the origin) into a `width × height` image with
    /// a z-buffer (the closest range wins a pixel), as PCL
    /// `createFromPointCloudWithFixedSize` does; PCL also fills empty floor/ceil neighbours of a
    /// projection, which is not reproduced. Points behind the camera or outside are dropped.
    pub fn from_points(points: &[[f64; 3]], intr: &PinholeIntrinsics) -> Result<Self> {
        intr.validate()?;
        let mut img = Self::empty(intr);
        for p in points {
            if !p.iter().all(|v| v.is_finite()) || p[2] <= 0.0 {
                continue;
            }
            let u = (intr.fx * p[0] / p[2] + intr.cx).round();
            let v = (intr.fy * p[1] / p[2] + intr.cy).round();
            if u < 0.0 || v < 0.0 || u >= intr.width as f64 || v >= intr.height as f64 {
                continue;
            }
            let i = v as usize * intr.width + u as usize;
            let q = p.map(|c| c as f32);
            let r = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).sqrt();
            if !img.ranges[i].is_finite() || r < img.ranges[i] {
                img.points[i] = q;
                img.ranges[i] = r;
            }
        }
        Ok(img)
    }

    fn empty(intr: &PinholeIntrinsics) -> Self {
        let n = intr.width * intr.height;
        RangeImage {
            width: intr.width,
            height: intr.height,
            points: vec![[0.0; 3]; n],
            ranges: vec![f32::NEG_INFINITY; n],
            fx_inv: 1.0 / intr.fx as f32,
            fy_inv: 1.0 / intr.fy as f32,
            cx: intr.cx as f32,
            cy: intr.cy as f32,
        }
    }

    /// Pixels per row.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Rows.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Number of pixels.
    pub fn len(&self) -> usize {
        self.ranges.len()
    }

    /// True when the image has no pixels.
    pub fn is_empty(&self) -> bool {
        self.ranges.is_empty()
    }

    /// True when pixel `i` holds a point (finite range).
    #[inline]
    pub fn is_valid(&self, i: usize) -> bool {
        self.ranges[i].is_finite()
    }

    /// Range of pixel `i` (−∞ = unobserved, +∞ = max range).
    #[inline]
    pub fn range(&self, i: usize) -> f32 {
        self.ranges[i]
    }

    /// 3-D point of pixel `i` (meaningful only where [`Self::is_valid`]).
    #[inline]
    pub fn point(&self, i: usize) -> [f32; 3] {
        self.points[i]
    }

    /// Number of valid pixels.
    pub fn valid_count(&self) -> usize {
        self.ranges.iter().filter(|r| r.is_finite()).count()
    }

    /// The 3-D point at sub-pixel (x, y) with the given range (PCL `calculate3DPoint`).
    pub(crate) fn point_at(&self, x: f32, y: f32, range: f32) -> [f32; 3] {
        let dx = (x - self.cx) * self.fx_inv;
        let dy = (y - self.cy) * self.fy_inv;
        let z = range / (dx * dx + dy * dy + 1.0).sqrt();
        [dx * z, dy * z, z]
    }
}
