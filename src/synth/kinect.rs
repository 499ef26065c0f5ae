//! A Kinect v2 model: 512 × 424 time-of-flight depth with registered colour, ray-cast exactly
//! against a [`Scene`], with distance-dependent depth noise, flying pixels at depth edges, missing
//! returns on grazing surfaces and out of range, colour noise, and front-/back-lit illumination.
//!
//! Sensor frame: metres, x right, y down, z forward (the optical axis), origin at the sensor.
//! Pixel `(u, v)` (column, row) looks along `((u + ½ − cx)/fx, (v + ½ − cy)/fy, 1)`, so a ray
//! parameter equals the depth z.

use super::raycast::{Hit, Ray};
use super::scene::{Scene, Surface};
use super::vecmath::*;
use crate::class::Class;
use crate::error::{Error, Result};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Sensor parameters (defaults: Kinect v2 depth camera).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KinectParams {
    /// Image width (pixels).
    pub width: usize,
    /// Image height (pixels).
    pub height: usize,
    /// Horizontal field of view (degrees).
    pub hfov_deg: f64,
    /// Vertical field of view (degrees).
    pub vfov_deg: f64,
    /// Nearest valid return (m).
    pub min_range: f64,
    /// Farthest valid return (m).
    pub max_range: f64,
    /// Depth noise σ at 1 m (m); σ(z) = `noise_at_1m` · z² (z in m).
    pub noise_at_1m: f64,
    /// Depth jump (m) between 4-neighbours that makes a pixel a depth edge.
    pub edge_threshold: f64,
    /// Probability that an edge pixel returns a mixed ("flying") depth.
    pub flying_probability: f64,
    /// Incidence angle (degrees) where grazing dropout starts.
    pub grazing_start_deg: f64,
    /// Incidence angle (degrees) where every return is lost.
    pub grazing_end_deg: f64,
    /// Probability of a random missing return anywhere.
    pub base_dropout: f64,
    /// Standard deviation of additive colour noise (per channel, [0, 1] units).
    pub color_noise: f64,
}

impl Default for KinectParams {
    fn default() -> Self {
        KinectParams {
            width: 512,
            height: 424,
            hfov_deg: 70.6,
            vfov_deg: 60.0,
            min_range: 0.5,
            max_range: 4.5,
            noise_at_1m: 0.0015,
            edge_threshold: 0.04,
            flying_probability: 0.3,
            grazing_start_deg: 72.0,
            grazing_end_deg: 88.0,
            base_dropout: 0.002,
            color_noise: 0.015,
        }
    }
}

impl KinectParams {
    /// Focal lengths and principal point `(fx, fy, cx, cy)` in pixels.
    pub fn intrinsics(&self) -> (f64, f64, f64, f64) {
        let fx = 0.5 * self.width as f64 / (0.5 * self.hfov_deg.to_radians()).tan();
        let fy = 0.5 * self.height as f64 / (0.5 * self.vfov_deg.to_radians()).tan();
        (fx, fy, 0.5 * self.width as f64, 0.5 * self.height as f64)
    }

    /// Depth noise σ (m) at depth `z` (m).
    pub fn sigma(&self, z: f64) -> f64 {
        self.noise_at_1m * z * z
    }

    /// Checks the parameters.
    pub fn validate(&self) -> Result<()> {
        let ok = self.width > 2
            && self.height > 2
            && self.hfov_deg > 0.0
            && self.hfov_deg < 170.0
            && self.vfov_deg > 0.0
            && self.vfov_deg < 170.0
            && self.min_range > 0.0
            && self.max_range > self.min_range
            && self.noise_at_1m >= 0.0
            && (0.0..=1.0).contains(&self.flying_probability)
            && (0.0..=1.0).contains(&self.base_dropout)
            && self.grazing_end_deg > self.grazing_start_deg;
        if ok {
            Ok(())
        } else {
            Err(Error::InvalidParameter(format!(
                "Kinect parameters out of range: {self:?}"
            )))
        }
    }
}

/// Illumination of a view (Mai et al. 2015, Table 1 conditions).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Lighting {
    /// Sun behind the camera: bright, contrasty fruit.
    FrontLit,
    /// Sun behind the canopy: the visible side is in shade, darker, lower-contrast fruit, veiling
    /// glare and translucent leaves.
    BackLit,
}

impl Lighting {
    /// `front` or `back`.
    pub fn name(self) -> &'static str {
        match self {
            Lighting::FrontLit => "front",
            Lighting::BackLit => "back",
        }
    }
}

/// Camera placement in the world frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraPose {
    /// Sensor position (world, m).
    pub position: V3,
    /// Rows: the sensor's x (right), y (down) and z (forward) axes in world coordinates; it maps
    /// world vectors to the sensor frame (`p_sensor = R (p_world − position)`).
    pub rotation: [V3; 3],
}

impl CameraPose {
    /// A camera at `position` looking at `target`, with world z up.
    pub fn look_at(position: V3, target: V3) -> CameraPose {
        let z = normalize(sub(target, position));
        let x = normalize(cross(z, [0.0, 0.0, 1.0]));
        let y = cross(z, x);
        CameraPose {
            position,
            rotation: [x, y, z],
        }
    }

    /// World point → sensor frame.
    pub fn to_sensor(&self, p: V3) -> V3 {
        let d = sub(p, self.position);
        [
            dot(self.rotation[0], d),
            dot(self.rotation[1], d),
            dot(self.rotation[2], d),
        ]
    }

    /// Sensor-frame vector → world vector.
    pub fn to_world_dir(&self, v: V3) -> V3 {
        let r = &self.rotation;
        add(add(scale(r[0], v[0]), scale(r[1], v[1])), scale(r[2], v[2]))
    }
}

/// The light of one view, in world coordinates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Light {
    /// Which condition.
    pub lighting: Lighting,
    /// Unit vector towards the sun (world).
    pub sun: V3,
    /// Direct sun strength.
    pub sun_strength: f64,
    /// Sky (ambient) strength.
    pub ambient: f64,
    /// Camera exposure multiplier.
    pub exposure: f64,
    /// Veiling glare added to every channel.
    pub haze: f64,
}

impl Light {
    /// The light for `lighting` given the camera's horizontal direction `forward` (world, unit),
    /// with the sun's azimuth and elevation jittered by `rng`.
    pub fn new(lighting: Lighting, forward: V3, rng: &mut ChaCha8Rng) -> Light {
        let fwd = normalize([forward[0], forward[1], 0.0]);
        let az: f64 = rng.random_range(-0.6..0.6);
        let (s, c) = az.sin_cos();
        let rot = [fwd[0] * c - fwd[1] * s, fwd[0] * s + fwd[1] * c, 0.0];
        match lighting {
            Lighting::FrontLit => {
                let el: f64 = rng.random_range(0.6..1.0);
                // Sun behind the camera: towards the sun is −forward.
                let sun = normalize([-rot[0] * el.cos(), -rot[1] * el.cos(), el.sin()]);
                Light {
                    lighting,
                    sun,
                    sun_strength: 0.95,
                    ambient: 0.38,
                    exposure: 1.0,
                    haze: 0.0,
                }
            }
            Lighting::BackLit => {
                let el: f64 = rng.random_range(0.35..0.7);
                let sun = normalize([rot[0] * el.cos(), rot[1] * el.cos(), el.sin()]);
                Light {
                    lighting,
                    sun,
                    sun_strength: 0.95,
                    ambient: 0.36,
                    exposure: 0.62,
                    haze: 0.07,
                }
            }
        }
    }
}

/// One simulated depth + colour frame, organised `width × height`, row-major.
///
/// Pixels without a return hold NaN positions, label −1 and instance −1, but still have a
/// colour-camera value in `image`.
#[derive(Debug, Clone)]
pub struct Frame {
    /// Image width.
    pub width: usize,
    /// Image height.
    pub height: usize,
    /// Measured points in the sensor frame (NaN when no return).
    pub points: Vec<V3>,
    /// Registered colour of each returned point, in [0, 1].
    pub colors: Vec<V3>,
    /// Ground-truth class per pixel (−1 no return; 3 for flying pixels).
    pub labels: Vec<i32>,
    /// Ground-truth instance per pixel (−1 no return or flying pixel).
    pub instances: Vec<i32>,
    /// What the colour camera saw at every pixel (sky included), in [0, 1].
    pub image: Vec<V3>,
    /// True (noise-free) depth of the first surface along each pixel ray (NaN for sky).
    pub true_depth: Vec<f64>,
    /// Instance of the first surface along each pixel ray (−1 for sky).
    pub first_instance: Vec<i32>,
}

impl Frame {
    /// Number of pixels with a return.
    pub fn valid_count(&self) -> usize {
        self.points.iter().filter(|p| p[2].is_finite()).count()
    }
}

/// Unit-depth ray direction (sensor frame) through pixel centre `(u, v)`; `u`, `v` may lie
/// outside the image.
/// `intr` is [`KinectParams::intrinsics`] (computed once per frame, not per pixel).
pub fn pixel_dir(intr: (f64, f64, f64, f64), u: f64, v: f64) -> V3 {
    let (fx, fy, cx, cy) = intr;
    [(u + 0.5 - cx) / fx, (v + 0.5 - cy) / fy, 1.0]
}

struct Primary {
    hit: Option<Hit>,
    depth: f64,
}

/// Renders one frame. Rows are processed in parallel; each row draws its random numbers from its
/// own generator seeded from `(seed, row)`, so the result does not depend on the thread count.
pub fn render(
    scene: &Scene,
    pose: &CameraPose,
    light: &Light,
    params: &KinectParams,
    seed: u64,
) -> Frame {
    let (w, h) = (params.width, params.height);
    let intr = params.intrinsics();
    // Pass 1: exact first hits (depth edges need the neighbours' depths).
    let primary: Vec<Primary> = (0..h)
        .into_par_iter()
        .flat_map_iter(|v| {
            (0..w)
                .map(move |u| {
                    let d = pose.to_world_dir(pixel_dir(intr, u as f64, v as f64));
                    let ray = Ray::new(pose.position, d);
                    let hit = scene.bvh.closest_hit(&ray, 1e-4, 50.0);
                    let depth = hit.map_or(f64::NAN, |h| h.t);
                    Primary { hit, depth }
                })
                .collect::<Vec<_>>()
        })
        .collect();

    // Pass 2: shading, noise, flying pixels, dropouts.
    let rows: Vec<Vec<PixelOut>> = (0..h)
        .into_par_iter()
        .map(|v| {
            let mut rng = ChaCha8Rng::seed_from_u64(sub_seed(seed, 0x6b696e65, v as u64));
            (0..w)
                .map(|u| shade_pixel(scene, pose, light, params, intr, &primary, u, v, &mut rng))
                .collect()
        })
        .collect();
    let n = w * h;
    let mut f = Frame {
        width: w,
        height: h,
        points: Vec::with_capacity(n),
        colors: Vec::with_capacity(n),
        labels: Vec::with_capacity(n),
        instances: Vec::with_capacity(n),
        image: Vec::with_capacity(n),
        true_depth: Vec::with_capacity(n),
        first_instance: Vec::with_capacity(n),
    };
    for (px, o) in rows.into_iter().flatten().enumerate() {
        f.points.push(o.point);
        f.colors.push(o.color);
        f.labels.push(o.label);
        f.instances.push(o.instance);
        f.image.push(o.image);
        f.true_depth.push(primary[px].depth);
        f.first_instance.push(o.first_instance);
    }
    f
}

struct PixelOut {
    point: V3,
    color: V3,
    label: i32,
    instance: i32,
    image: V3,
    first_instance: i32,
}

/// Sky colour seen along world direction `d`.
fn sky(light: &Light, d: V3) -> V3 {
    let up = d[2].clamp(0.0, 1.0);
    let sun = dot(normalize(d), light.sun).max(0.0).powi(8);
    match light.lighting {
        Lighting::FrontLit => lerp([0.70, 0.80, 0.92], [0.45, 0.62, 0.90], up),
        Lighting::BackLit => {
            let c = lerp([0.93, 0.95, 0.97], [0.80, 0.87, 0.96], up);
            lerp(c, [1.0, 1.0, 0.98], sun)
        }
    }
}

/// Shaded colour (before exposure) of the surface at `hit` seen along world direction `d`.
fn shade(scene: &Scene, light: &Light, hit: &Hit, p: V3, d: V3) -> V3 {
    let view = scale(normalize(d), -1.0);
    let gn = scene.geometric_normal(hit);
    let front = dot(gn, view) >= 0.0;
    let mut n = scene.shading_normal(hit);
    if dot(n, view) < 0.0 {
        n = scale(n, -1.0);
    }
    let albedo = scene.albedo(hit, p, front);
    let ndl = dot(n, light.sun);
    let lit = |dir: V3| {
        let origin = axpy(
            axpy(p, 2e-4, dir),
            1e-4,
            scale(gn, if front { 1.0 } else { -1.0 }),
        );
        !scene.bvh.any_hit(&Ray::new(origin, dir), 1e-5, 20.0)
    };
    let sky_term = light.ambient * (0.55 + 0.45 * n[2].clamp(-1.0, 1.0));
    let mut c = scale(albedo, sky_term);
    let surface = &scene.material(hit).surface;
    if ndl > 0.0 {
        if lit(light.sun) {
            c = axpy(c, light.sun_strength * ndl, albedo);
            if let Surface::Apple(_) = surface {
                // Waxy highlight.
                let half = normalize(add(light.sun, view));
                let spec = dot(n, half).max(0.0).powi(40) * 0.35;
                c = add(c, [spec; 3]);
            }
        }
    } else if let Surface::Leaf { .. } = surface
        && lit(light.sun)
    {
        // Sunlight through the blade: yellow-green glow.
        let t = 0.45 * light.sun_strength * (-ndl);
        c = add(c, mul(scale(albedo, t), [1.2, 1.5, 0.7]));
    }
    c
}

#[allow(clippy::too_many_arguments)]
fn shade_pixel(
    scene: &Scene,
    pose: &CameraPose,
    light: &Light,
    params: &KinectParams,
    intr: (f64, f64, f64, f64),
    primary: &[Primary],
    u: usize,
    v: usize,
    rng: &mut ChaCha8Rng,
) -> PixelOut {
    let (w, h) = (params.width, params.height);
    let idx = v * w + u;
    let dir_s = pixel_dir(intr, u as f64, v as f64);
    let d = pose.to_world_dir(dir_s);
    let expose = |c: V3| -> V3 {
        let e = light.exposure;
        [
            e * c[0] + light.haze,
            e * c[1] + light.haze,
            e * c[2] + light.haze * 1.05,
        ]
    };
    let noisy = |c: V3, rng: &mut ChaCha8Rng| -> V3 {
        let s = params.color_noise;
        let mut o = [0.0; 3];
        for k in 0..3 {
            let shot = s * (0.5 + c[k].max(0.0).sqrt());
            o[k] = (c[k] + shot * gauss(rng)).clamp(0.0, 1.0);
        }
        o
    };
    let none = [f64::NAN; 3];
    let p0 = &primary[idx];
    let Some(hit) = p0.hit else {
        let img = noisy(expose(sky(light, d)), rng);
        return PixelOut {
            point: none,
            color: [0.0; 3],
            label: -1,
            instance: -1,
            image: img,
            first_instance: -1,
        };
    };
    let z = p0.depth;
    let pw = axpy(pose.position, z, d);
    let mat = scene.material(&hit);
    let color = noisy(expose(shade(scene, light, &hit, pw, d)), rng);
    // The random draws below happen for every hit pixel in a fixed order (determinism).
    let r_fly: f64 = rng.random();
    let r_mix: f64 = rng.random();
    let r_drop: f64 = rng.random();
    let noise = gauss(rng);
    let mut out = PixelOut {
        point: none,
        color: [0.0; 3],
        label: -1,
        instance: -1,
        image: color,
        first_instance: mat.instance,
    };
    // Depth edge: the 4-neighbour with the largest depth jump.
    let mut jump: Option<(f64, usize)> = None;
    let neighbours = [
        (u > 0).then(|| idx - 1),
        (u + 1 < w).then(|| idx + 1),
        (v > 0).then(|| idx - w),
        (v + 1 < h).then(|| idx + w),
    ];
    for nb in neighbours.into_iter().flatten() {
        let zn = primary[nb].depth;
        if zn.is_finite() && (zn - z).abs() > params.edge_threshold {
            let dz = (zn - z).abs();
            if jump.is_none_or(|(b, _)| dz > b) {
                jump = Some((dz, nb));
            }
        }
    }
    let (mut depth, mut label, mut instance, mut pcolor) = (z, mat.class.id(), mat.instance, color);
    let mut flying = false;
    if let Some((_, nb)) = jump
        && r_fly < params.flying_probability
    {
        let zn = primary[nb].depth;
        let t = 0.1 + 0.8 * r_mix;
        depth = z + t * (zn - z);
        label = Class::Other.id();
        instance = -1;
        // A mixed pixel also mixes colour; approximate the neighbour's with this pixel's.
        pcolor = scale(color, 0.9);
        flying = true;
    }
    // Grazing-angle dropout (not for flying pixels, which have no single surface).
    let mut n = scene.shading_normal(&hit);
    let view = scale(normalize(d), -1.0);
    if dot(n, view) < 0.0 {
        n = scale(n, -1.0);
    }
    let incidence = dot(n, view).clamp(0.0, 1.0).acos().to_degrees();
    let p_graze = if flying {
        0.0
    } else {
        smoothstep(params.grazing_start_deg, params.grazing_end_deg, incidence)
    };
    if r_drop < params.base_dropout + (1.0 - params.base_dropout) * p_graze {
        return out;
    }
    depth += params.sigma(depth) * noise;
    if !(params.min_range..=params.max_range).contains(&depth) {
        return out;
    }
    out.point = scale(dir_s, depth);
    out.color = pcolor;
    out.label = label;
    out.instance = instance;
    out
}
