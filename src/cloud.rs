//! [`PointCloud`]: the one data structure every stage borrows.
//!
//! Positions are metres in the sensor frame (f64). Colours are f64 in [0, 1] (u8/255, the Open3D
//! convention); writers store `round(clamp(c, 0, 1) · 255)` unless the source held float colours.
//! Optional per-point attributes are `None` when absent, never empty vectors of the wrong length:
//! [`PointCloud::validate`] checks that every present attribute has one entry per point.

use crate::error::{Error, Result};

/// Storage type of a scalar in a file. Readers record it so writers can round-trip without loss.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum ScalarKind {
    /// Signed 8-bit integer (`char`, `int8`).
    I8,
    /// Unsigned 8-bit integer (`uchar`, `uint8`).
    U8,
    /// Signed 16-bit integer (`short`, `int16`).
    I16,
    /// Unsigned 16-bit integer (`ushort`, `uint16`).
    U16,
    /// Signed 32-bit integer (`int`, `int32`).
    I32,
    /// Unsigned 32-bit integer (`uint`, `uint32`).
    U32,
    /// 32-bit float (`float`, `float32`).
    F32,
    /// 64-bit float (`double`, `float64`).
    F64,
}

/// A named per-point scalar the pipeline does not interpret (intensity, confidence, …), kept so
/// that converting a file never drops data.
#[derive(Debug, Clone, PartialEq)]
pub struct ScalarField {
    /// Property name as it appeared in the source file.
    pub name: String,
    /// Storage type in the source file; writers use it.
    pub kind: ScalarKind,
    /// One value per point (integers are exact up to 2^53).
    pub values: Vec<f64>,
}

/// Row-major organisation of a cloud that came from a depth image (`width × height` pixels).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Organization {
    /// Pixels per row.
    pub width: usize,
    /// Number of rows.
    pub height: usize,
}

/// A coloured, optionally labelled point cloud.
///
/// Every `Option<Vec<_>>` attribute, when present, has exactly `positions.len()` entries.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PointCloud {
    /// Point coordinates in metres.
    pub positions: Vec<[f64; 3]>,
    /// RGB in [0, 1].
    pub colors: Option<Vec<[f64; 3]>>,
    /// Unit normals (NaN where undefined).
    pub normals: Option<Vec<[f64; 3]>>,
    /// Surface variation λ0 / (λ0 + λ1 + λ2) from normal estimation.
    pub curvature: Option<Vec<f64>>,
    /// Per-point class: 0 apple, 1 branch, 2 leaf, 3 other (see [`crate::Class`]); −1 = unlabelled.
    pub labels: Option<Vec<i32>>,
    /// Per-point instance or segment id; −1 = none.
    pub instances: Option<Vec<i32>>,
    /// Properties kept by name that Pomona does not interpret.
    pub fields: Vec<ScalarField>,
    /// Sensor position in the cloud's frame, when known (PCD `VIEWPOINT`, synthetic scans).
    pub viewpoint: Option<[f64; 3]>,
    /// Image layout when the source was organised and every pixel is still present in order.
    pub organization: Option<Organization>,
    /// For each point, its row in the source file, when rows were dropped on reading (organised
    /// clouds with NaN pixels dropped) — so results can be mapped back to pixels.
    pub source_index: Option<Vec<usize>>,
    /// Storage precision of the coordinates in the source (writers keep it; default F32).
    pub position_kind: Option<ScalarKind>,
    /// True when the source stored colours as floats in [0, 1] rather than u8.
    pub float_colors: bool,
}

impl PointCloud {
    /// A cloud with positions only.
    pub fn from_positions(positions: Vec<[f64; 3]>) -> Self {
        PointCloud {
            positions,
            ..Default::default()
        }
    }

    /// A cloud with positions and 8-bit RGB colours (stored as [0, 1] floats, as every reader
    /// does), for building small clouds in code. Colours past the last position are ignored;
    /// missing ones are black.
    pub fn from_rgb8(positions: Vec<[f64; 3]>, colors: &[[u8; 3]]) -> Self {
        let colors = (0..positions.len())
            .map(|i| colors.get(i).copied().unwrap_or([0; 3]).map(color_from_u8))
            .collect();
        PointCloud {
            positions,
            colors: Some(colors),
            ..Default::default()
        }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.positions.len()
    }

    /// True when there are no points.
    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// Looks up an extra scalar field by name.
    pub fn field(&self, name: &str) -> Option<&ScalarField> {
        self.fields.iter().find(|f| f.name == name)
    }

    /// Checks that every present attribute has one entry per point.
    pub fn validate(&self) -> Result<()> {
        let n = self.len();
        let check = |name: &str, len: Option<usize>| -> Result<()> {
            match len {
                Some(l) if l != n => Err(Error::InvalidInput(format!(
                    "cloud attribute `{name}` has {l} entries for {n} points"
                ))),
                _ => Ok(()),
            }
        };
        check("colors", self.colors.as_ref().map(Vec::len))?;
        check("normals", self.normals.as_ref().map(Vec::len))?;
        check("curvature", self.curvature.as_ref().map(Vec::len))?;
        check("labels", self.labels.as_ref().map(Vec::len))?;
        check("instances", self.instances.as_ref().map(Vec::len))?;
        check("source_index", self.source_index.as_ref().map(Vec::len))?;
        for f in &self.fields {
            check(&f.name, Some(f.values.len()))?;
        }
        if let Some(o) = self.organization
            && o.width * o.height != n
        {
            return Err(Error::InvalidInput(format!(
                "organised cloud {}×{} holds {n} points",
                o.width, o.height
            )));
        }
        Ok(())
    }

    /// The index of the first point with a non-finite coordinate, if any.
    pub fn first_non_finite(&self) -> Option<usize> {
        self.positions
            .iter()
            .position(|p| !(p[0].is_finite() && p[1].is_finite() && p[2].is_finite()))
    }

    /// Axis-aligned bounds `(min, max)` over finite points; `None` when there are none.
    pub fn bounds(&self) -> Option<([f64; 3], [f64; 3])> {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        let mut any = false;
        for p in &self.positions {
            if p.iter().all(|v| v.is_finite()) {
                any = true;
                for a in 0..3 {
                    lo[a] = lo[a].min(p[a]);
                    hi[a] = hi[a].max(p[a]);
                }
            }
        }
        any.then_some((lo, hi))
    }

    /// A new cloud holding the given rows, in the given order, with every attribute carried over.
    ///
    /// Filters return indices; call this once at the end of a chain rather than per stage.
    /// The organisation is dropped (rows are no longer a full image) and `source_index` is
    /// composed so that each output row still points at its row in the original file.
    pub fn select(&self, indices: &[usize]) -> PointCloud {
        fn pick<T: Copy>(v: &[T], idx: &[usize]) -> Vec<T> {
            idx.iter().map(|&i| v[i]).collect()
        }
        let source_index = match &self.source_index {
            Some(s) => pick(s, indices),
            None => indices.to_vec(),
        };
        PointCloud {
            positions: pick(&self.positions, indices),
            colors: self.colors.as_deref().map(|c| pick(c, indices)),
            normals: self.normals.as_deref().map(|c| pick(c, indices)),
            curvature: self.curvature.as_deref().map(|c| pick(c, indices)),
            labels: self.labels.as_deref().map(|c| pick(c, indices)),
            instances: self.instances.as_deref().map(|c| pick(c, indices)),
            fields: self
                .fields
                .iter()
                .map(|f| ScalarField {
                    name: f.name.clone(),
                    kind: f.kind,
                    values: pick(&f.values, indices),
                })
                .collect(),
            viewpoint: self.viewpoint,
            organization: None,
            source_index: Some(source_index),
            position_kind: self.position_kind,
            float_colors: self.float_colors,
        }
    }
}

/// Converts a colour channel in [0, 1] to u8 the Open3D way: `round(clamp(c, 0, 1) · 255)`.
pub fn color_to_u8(c: f64) -> u8 {
    (c.clamp(0.0, 1.0) * 255.0).round() as u8
}

/// Converts a u8 colour channel to [0, 1].
pub fn color_from_u8(c: u8) -> f64 {
    f64::from(c) / 255.0
}
