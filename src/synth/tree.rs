//! Procedural growth of a tall-spindle apple tree: a tapered central leader, scaffold branches
//! that bend under gravity, twigs with leaves, spur rosettes, and fruit clusters.
//!
//! World frame: metres, z up, the trunk at the origin, the orchard row along x.

use super::apple::{Apple, SizeDistribution};
use super::leaf::Leaf;
use super::vecmath::*;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;

/// Parameters of the tree generator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TreeParams {
    /// Height of the central leader (m).
    pub height: f64,
    /// Trunk radius at the ground (m).
    pub trunk_radius: f64,
    /// Number of scaffold branches.
    pub scaffolds: usize,
    /// Longest scaffold length (m), at the bottom of the canopy.
    pub scaffold_length: f64,
    /// Lowest scaffold height (m).
    pub canopy_bottom: f64,
    /// Multiplier on leaf density (1 = a few thousand leaves).
    pub leaf_density: f64,
    /// Number of fruit clusters attempted.
    pub clusters: usize,
    /// Largest number of apples in one cluster.
    pub max_cluster: usize,
    /// How strongly leaves face the light (0 = isotropic).
    pub leaf_light_bias: f64,
    /// Apple diameter distribution.
    pub sizes: SizeDistribution,
    /// Also grow the two neighbours in the row (about 1 m to either side).
    pub neighbours: bool,
}

impl Default for TreeParams {
    fn default() -> Self {
        TreeParams {
            height: 2.9,
            trunk_radius: 0.042,
            scaffolds: 14,
            scaffold_length: 0.75,
            canopy_bottom: 0.7,
            leaf_density: 1.0,
            clusters: 30,
            max_cluster: 4,
            leaf_light_bias: 1.0,
            sizes: SizeDistribution::default(),
            neighbours: true,
        }
    }
}

/// Kind of a woody axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BranchKind {
    /// The central leader.
    Trunk,
    /// A scaffold branch off the leader.
    Scaffold,
    /// A twig or spur.
    Twig,
    /// A fruit stalk (pedicel).
    Stalk,
}

/// A tapered, curved woody axis: a polyline with a radius per vertex.
#[derive(Debug, Clone, PartialEq)]
pub struct Branch {
    /// What it is.
    pub kind: BranchKind,
    /// Centre-line points from base to tip.
    pub points: Vec<V3>,
    /// Radius at each point.
    pub radii: Vec<f64>,
}

impl Branch {
    /// Position and radius at fraction `f` ∈ [0, 1] of the polyline's vertex range.
    pub fn at(&self, f: f64) -> (V3, f64, V3) {
        let n = self.points.len();
        let x = f.clamp(0.0, 1.0) * (n - 1) as f64;
        let i = (x.floor() as usize).min(n - 2);
        let t = x - i as f64;
        let p = lerp(self.points[i], self.points[i + 1], t);
        let r = self.radii[i] + t * (self.radii[i + 1] - self.radii[i]);
        (p, r, normalize(sub(self.points[i + 1], self.points[i])))
    }

    /// Polyline length.
    pub fn length(&self) -> f64 {
        self.points.windows(2).map(|w| norm(sub(w[1], w[0]))).sum()
    }

    /// Distance from `p` to the branch surface (negative inside).
    pub fn surface_distance(&self, p: V3) -> f64 {
        let mut best = f64::INFINITY;
        for i in 0..self.points.len() - 1 {
            let d = segment_distance(p, self.points[i], self.points[i + 1])
                - self.radii[i].max(self.radii[i + 1]);
            best = best.min(d);
        }
        best
    }
}

/// A grown tree: woody axes, leaves and apples, all in the world frame.
#[derive(Debug, Clone)]
pub struct Tree {
    /// Trunk first, then scaffolds, twigs and fruit stalks.
    pub branches: Vec<Branch>,
    /// Leaf blades.
    pub leaves: Vec<Leaf>,
    /// Apples.
    pub apples: Vec<Apple>,
    /// Direction the tree's leaves and blush face (towards the sunny sky), unit.
    pub light: V3,
}

impl Tree {
    /// Moves the whole tree by `d` (used to place neighbours along the row).
    pub fn translate(&mut self, d: V3) {
        for b in &mut self.branches {
            for p in &mut b.points {
                *p = add(*p, d);
            }
        }
        for l in &mut self.leaves {
            l.base = add(l.base, d);
        }
        for a in &mut self.apples {
            a.centre = add(a.centre, d);
        }
    }
}

/// Grows an axis from `base` along `dir`: `segments` steps of `length / segments`, bending by
/// random turns of `wiggle` radians per step and drooping by `droop` per step (gravitropism).
#[allow(clippy::too_many_arguments)]
fn grow_axis(
    rng: &mut ChaCha8Rng,
    kind: BranchKind,
    base: V3,
    dir: V3,
    length: f64,
    r0: f64,
    r1: f64,
    segments: usize,
    wiggle: f64,
    droop: f64,
) -> Branch {
    let step = length / segments as f64;
    let mut p = base;
    let mut d = normalize(dir);
    let mut points = vec![p];
    let mut radii = vec![r0];
    for i in 1..=segments {
        let turn = scale(random_unit(rng), wiggle);
        d = normalize(add(d, turn));
        d = normalize([d[0], d[1], d[2] - droop]);
        p = axpy(p, step, d);
        points.push(p);
        let f = i as f64 / segments as f64;
        radii.push(r0 + (r1 - r0) * f.powf(0.8));
    }
    Branch {
        kind,
        points,
        radii,
    }
}

/// Grows one tree.
pub fn grow(params: &TreeParams, rng: &mut ChaCha8Rng) -> Tree {
    let sun_az: f64 = rng.random_range(0.0..TAU);
    let light = normalize([0.5 * sun_az.cos(), 0.5 * sun_az.sin(), 1.0]);
    let mut branches = Vec::new();
    let h = params.height * rng.random_range(0.92..1.08);
    let trunk = grow_axis(
        rng,
        BranchKind::Trunk,
        [0.0, 0.0, -0.05],
        [0.0, 0.0, 1.0],
        h,
        params.trunk_radius,
        0.006,
        40,
        0.025,
        0.0,
    );
    branches.push(trunk.clone());

    // Scaffolds: phyllotactic azimuths, shorter towards the top.
    let mut az: f64 = rng.random_range(0.0..TAU);
    let top = 0.92 * h;
    for k in 0..params.scaffolds {
        let f = (k as f64 + rng.random_range(0.0..0.8)) / params.scaffolds as f64;
        let z = params.canopy_bottom + f * (top - params.canopy_bottom);
        let (base, r_trunk, _) = trunk.at((z + 0.05) / h);
        az += 2.4 + rng.random_range(-0.3..0.3);
        let rel = (z - params.canopy_bottom) / (top - params.canopy_bottom);
        let len = params.scaffold_length * (1.0 - 0.6 * rel) * rng.random_range(0.8..1.15);
        let elev: f64 = rng.random_range(0.15..0.65);
        let dir = [az.cos() * elev.cos(), az.sin() * elev.cos(), elev.sin()];
        let r0 = (0.55 * r_trunk).clamp(0.008, 0.022);
        let segs = ((len / 0.04).ceil() as usize).max(6);
        branches.push(grow_axis(
            rng,
            BranchKind::Scaffold,
            base,
            dir,
            len,
            r0,
            0.003,
            segs,
            0.06,
            0.025,
        ));
    }

    // Twigs along the scaffolds and the upper leader.
    let n_scaf = branches.len();
    for bi in 0..n_scaf {
        let parent = branches[bi].clone();
        let plen = parent.length();
        let (start, spacing) = if parent.kind == BranchKind::Trunk {
            ((params.canopy_bottom + 0.1) / h, 0.06)
        } else {
            (0.12, 0.045)
        };
        let mut f = start + rng.random_range(0.0..0.05);
        while f < 0.95 {
            let (p, r, t) = parent.at(f);
            let (a, b) = basis(t);
            let ang: f64 = rng.random_range(0.0..TAU);
            let side = add(scale(a, ang.cos()), scale(b, ang.sin()));
            let dir = normalize(add(axpy(side, 0.5, t), [0.0, 0.0, 0.35]));
            let base = axpy(p, 0.6 * r, side);
            let len = rng.random_range(0.08..0.32) * (1.0 - 0.4 * f);
            branches.push(grow_axis(
                rng,
                BranchKind::Twig,
                base,
                dir,
                len,
                (0.45 * r).clamp(0.0025, 0.006),
                0.0015,
                6,
                0.12,
                0.02,
            ));
            f += spacing / plen.max(0.1) * rng.random_range(0.7..1.3);
        }
    }

    // Fruit clusters on spurs along scaffolds and twigs.
    let mut apples: Vec<Apple> = Vec::new();
    let woody: Vec<Branch> = branches.clone();
    let n_wood = branches.len();
    let mut tries = 0;
    let mut clusters = 0;
    while clusters < params.clusters && tries < params.clusters * 20 {
        tries += 1;
        let bi = rng.random_range(1..n_wood);
        let br = &woody[bi];
        let (p, r, _) = br.at(rng.random_range(0.2..0.95));
        let n_in = 1 + (rng.random::<f64>().powf(1.5) * params.max_cluster as f64) as usize;
        let n_in = n_in.min(params.max_cluster);
        let mut cluster: Vec<Apple> = Vec::new();
        let spur = axpy(p, -r, [0.0, 0.0, 1.0]);
        for m in 0..n_in {
            let d = params.sizes.sample(rng);
            let rad = d / 2.0;
            let mut placed = None;
            for _ in 0..10 {
                let c = if m == 0 {
                    let jitter = scale(random_unit(rng), 0.01);
                    add(
                        add(spur, [0.0, 0.0, -(rad + rng.random_range(0.015..0.035))]),
                        jitter,
                    )
                } else {
                    let prev = &cluster[rng.random_range(0..cluster.len())];
                    let phi: f64 = rng.random_range(0.0..TAU);
                    let tilt: f64 = rng.random_range(-0.35..0.6);
                    let dir = [phi.cos() * tilt.cos(), phi.sin() * tilt.cos(), -tilt.sin()];
                    axpy(prev.centre, prev.radius + rad, dir)
                };
                let clear_apples = apples
                    .iter()
                    .chain(cluster.iter())
                    .all(|o| norm(sub(o.centre, c)) >= o.radius + rad - 1e-4);
                let clear_wood = woody.iter().all(|w| {
                    w.surface_distance(c) > rad * 1.02
                        || w.kind == BranchKind::Twig && w.surface_distance(c) > rad * 0.9
                });
                if clear_apples && clear_wood && c[2] > 0.3 {
                    placed = Some(c);
                    break;
                }
            }
            let Some(c) = placed else { break };
            let axis = normalize(add(normalize(sub(spur, c)), scale(random_unit(rng), 0.25)));
            let side = normalize([c[0], c[1], 0.0]);
            let sun_side = normalize(add(light, side));
            cluster.push(Apple::random(rng, c, d, axis, sun_side));
        }
        if !cluster.is_empty() {
            for a in &cluster {
                // A short fruit stalk from the spur to the cavity.
                let top = axpy(a.centre, a.radius * (a.flatten - a.cavity_depth), a.axis);
                let st = sub(spur, top);
                let len = norm(st);
                if len > 0.005 {
                    branches.push(Branch {
                        kind: BranchKind::Stalk,
                        points: vec![top, axpy(top, 0.5, st), spur],
                        radii: vec![0.0015, 0.0016, 0.0018],
                    });
                }
            }
            apples.extend(cluster);
            clusters += 1;
        }
    }

    // Leaves: along twigs, and rosettes on spurs along scaffolds and the leader.
    let mut leaves = Vec::new();
    let density = params.leaf_density.max(0.0);
    for br in branches.iter().filter(|b| b.kind != BranchKind::Stalk) {
        let len = br.length();
        let (every, rosette) = match br.kind {
            BranchKind::Twig => (0.011, 1usize),
            BranchKind::Scaffold => (0.05, 6),
            BranchKind::Trunk => (0.09, 5),
            BranchKind::Stalk => continue,
        };
        let start = if br.kind == BranchKind::Trunk {
            params.canopy_bottom / h
        } else {
            0.1
        };
        let mut s = start * len + rng.random_range(0.0..every);
        while s < len {
            let f = s / len;
            let (p, r_br, t) = br.at(f);
            let count = if rosette == 1 {
                1
            } else {
                rng.random_range(rosette - 2..rosette + 3)
            };
            for _ in 0..count {
                // Density ≤ 1 thins the slots; above 1 a slot holds ⌊d⌋ or ⌈d⌉ leaves.
                let r: f64 = rng.random();
                let here = if density <= 1.0 {
                    usize::from(r <= density)
                } else {
                    density.floor() as usize + usize::from(r < density.fract())
                };
                for _ in 0..here {
                    let (a, b) = basis(t);
                    let ang: f64 = rng.random_range(0.0..TAU);
                    let out = add(scale(a, ang.cos()), scale(b, ang.sin()));
                    let petiole = rng.random_range(0.01..0.03);
                    let base = axpy(axpy(p, r_br, out), petiole, normalize(axpy(out, 0.4, t)));
                    let leaf = Leaf::random(
                        rng,
                        base,
                        normalize(axpy(out, 0.5, t)),
                        light,
                        params.leaf_light_bias,
                    );
                    let cen = leaf.centre();
                    let inside = apples.iter().any(|ap| {
                        norm(sub(ap.centre, cen)) < ap.radius + 0.012
                            || norm(sub(ap.centre, leaf.base)) < ap.radius + 0.004
                    });
                    if !inside {
                        leaves.push(leaf);
                    }
                }
            }
            s += every * rng.random_range(0.7..1.3);
        }
    }
    Tree {
        branches,
        leaves,
        apples,
        light,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// Apples hang from their spur: every fruit stalk leaves its apple's cavity outwards, close to
    /// the apple's stalk axis, and almost no apple hangs stalk-down. (An earlier version added a
    /// 0.25 m random vector to the unnormalised 6–8 cm centre-to-spur vector, so the axes were
    /// nearly uniform: median tilt 77° from up, 215 of 573 apples stalk-down, and their stalks
    /// ran through the fruit.)
    #[test]
    fn apples_hang_from_their_spurs() {
        let (mut tilts, mut stalks) = (Vec::new(), 0usize);
        for seed in 0..3u64 {
            let tree = grow(&TreeParams::default(), &mut ChaCha8Rng::seed_from_u64(seed));
            assert!(!tree.apples.is_empty());
            for a in &tree.apples {
                tilts.push(a.axis[2].clamp(-1.0, 1.0).acos().to_degrees());
                let top = axpy(a.centre, a.radius * (a.flatten - a.cavity_depth), a.axis);
                let Some(s) = tree
                    .branches
                    .iter()
                    .find(|b| b.kind == BranchKind::Stalk && norm(sub(b.points[0], top)) < 1e-12)
                else {
                    continue;
                };
                stalks += 1;
                let st = normalize(sub(s.points[2], top));
                let angle = dot(st, a.axis).clamp(-1.0, 1.0).acos().to_degrees();
                assert!(angle < 45.0, "stalk {angle:.0}° off its apple's axis");
            }
        }
        assert!(
            stalks * 10 >= tilts.len() * 9,
            "{stalks} stalks for {} apples",
            tilts.len()
        );
        tilts.sort_by(f64::total_cmp);
        let median = tilts[tilts.len() / 2];
        let down = tilts.iter().filter(|&&t| t > 90.0).count();
        assert!(median < 40.0, "median tilt from up {median:.0}°");
        assert!(
            down * 100 <= tilts.len(),
            "{down} of {} apples stalk-down",
            tilts.len()
        );
    }
}
