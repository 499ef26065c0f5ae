//! A ray-castable orchard scene: the grown tree, the ground and a trellis post, triangulated,
//! with per-triangle materials (class, instance, colouring) and smooth shading normals.

use super::apple::Apple;
use super::leaf::Leaf;
use super::raycast::{Bvh, Hit, Triangle};
use super::tree::{BranchKind, Tree};
use super::vecmath::*;
use crate::class::Class;

/// Latitude rings and segments of an apple mesh (chord error ≈ 0.4 mm at r = 43 mm).
pub const APPLE_RINGS: usize = 12;
/// Segments around an apple mesh.
pub const APPLE_SEGMENTS: usize = 24;

/// How a surface is coloured.
#[derive(Debug, Clone, PartialEq)]
pub enum Surface {
    /// Bark with a base colour and furrow noise.
    Bark {
        /// Base albedo.
        tint: V3,
        /// Strength of the furrow texture in [0, 1].
        texture: f64,
    },
    /// A leaf blade with upper and lower colours.
    Leaf {
        /// Upper-side albedo.
        upper: V3,
        /// Lower-side albedo.
        lower: V3,
    },
    /// The apple with this index in [`Scene::apples`].
    Apple(usize),
    /// Soil and grass.
    Ground,
    /// A weathered wooden trellis post.
    Post,
}

/// What a triangle belongs to.
#[derive(Debug, Clone, PartialEq)]
pub struct Material {
    /// Ground-truth class.
    pub class: Class,
    /// Ground-truth instance id (apples: their index; other parts: unique ids after them).
    pub instance: i32,
    /// Colouring.
    pub surface: Surface,
}

/// A triangulated scene ready for ray casting.
#[derive(Debug, Clone)]
pub struct Scene {
    /// BVH over every triangle.
    pub bvh: Bvh,
    /// Material index of each triangle.
    pub tri_material: Vec<u32>,
    /// Smooth vertex normals of each triangle (unit).
    pub tri_normals: Vec<[V3; 3]>,
    /// Per-vertex surface coordinates (leaf blade `(s, w)`; zero elsewhere).
    pub tri_uv: Vec<[[f64; 2]; 3]>,
    /// Materials.
    pub materials: Vec<Material>,
    /// Apples, indexed by their instance id.
    pub apples: Vec<Apple>,
    /// One BVH per apple, over that apple's triangles alone (for visible fractions).
    pub apple_bvhs: Vec<Bvh>,
    /// Number of leaves and branches, for the sidecar.
    pub leaf_count: usize,
    /// Number of woody axes (trunk, scaffolds, twigs, stalks).
    pub branch_count: usize,
    /// Per-scene seed for colour texture noise.
    pub noise_seed: u64,
}

/// Collects triangles with materials and normals.
struct Builder {
    tris: Vec<Triangle>,
    mat: Vec<u32>,
    normals: Vec<[V3; 3]>,
    uv: Vec<[[f64; 2]; 3]>,
    materials: Vec<Material>,
}

impl Builder {
    fn add_mesh(&mut self, v: &[V3], uv: Option<&[[f64; 2]]>, f: &[[u32; 3]], material: Material) {
        let m = self.materials.len() as u32;
        self.materials.push(material);
        // Area-weighted vertex normals.
        let mut vn = vec![[0.0; 3]; v.len()];
        for t in f {
            let (a, b, c) = (v[t[0] as usize], v[t[1] as usize], v[t[2] as usize]);
            let n = cross(sub(b, a), sub(c, a));
            for &i in t {
                vn[i as usize] = add(vn[i as usize], n);
            }
        }
        for n in &mut vn {
            *n = normalize(*n);
        }
        for t in f {
            let idx = [t[0] as usize, t[1] as usize, t[2] as usize];
            self.tris.push([v[idx[0]], v[idx[1]], v[idx[2]]]);
            self.normals.push([vn[idx[0]], vn[idx[1]], vn[idx[2]]]);
            self.uv.push(match uv {
                Some(uv) => [uv[idx[0]], uv[idx[1]], uv[idx[2]]],
                None => [[0.0; 2]; 3],
            });
            self.mat.push(m);
        }
    }
}

/// A tube around a polyline (`sides` vertices per ring) with a closed tip.
fn tube(points: &[V3], radii: &[f64], sides: usize) -> (Vec<V3>, Vec<[u32; 3]>) {
    let n = points.len();
    let mut v = Vec::with_capacity(n * sides + 1);
    // Parallel-transported frame.
    let t0 = normalize(sub(points[1], points[0]));
    let (mut a, _) = basis(t0);
    for i in 0..n {
        let t = if i == 0 {
            t0
        } else if i == n - 1 {
            normalize(sub(points[i], points[i - 1]))
        } else {
            normalize(sub(points[i + 1], points[i - 1]))
        };
        a = normalize(sub(a, scale(t, dot(a, t))));
        let b = cross(t, a);
        for j in 0..sides {
            let ang = std::f64::consts::TAU * j as f64 / sides as f64;
            let d = add(scale(a, ang.cos()), scale(b, ang.sin()));
            v.push(axpy(points[i], radii[i], d));
        }
    }
    let mut f = Vec::with_capacity(2 * (n - 1) * sides + sides);
    for i in 0..n - 1 {
        for j in 0..sides {
            let p = |ii: usize, jj: usize| (ii * sides + jj % sides) as u32;
            f.push([p(i, j), p(i, j + 1), p(i + 1, j + 1)]);
            f.push([p(i, j), p(i + 1, j + 1), p(i + 1, j)]);
        }
    }
    let tip = v.len() as u32;
    let last = points[n - 1];
    let dir = normalize(sub(points[n - 1], points[n - 2]));
    v.push(axpy(last, radii[n - 1] * 0.5, dir));
    for j in 0..sides {
        let p = |jj: usize| ((n - 1) * sides + jj % sides) as u32;
        f.push([p(j), p(j + 1), tip]);
    }
    (v, f)
}

impl Scene {
    /// Triangulates trees (the first is the scanned tree, the others its neighbours in the row)
    /// with a ground plane and a trellis post at `post_x` along the row. Apples of all trees are
    /// numbered in order, tree by tree.
    pub fn build(trees: &[Tree], post_x: f64, noise_seed: u64) -> Scene {
        let apples: Vec<Apple> = trees
            .iter()
            .flat_map(|t| t.apples.iter().cloned())
            .collect();
        let branches: Vec<&super::tree::Branch> = trees.iter().flat_map(|t| &t.branches).collect();
        let leaves: Vec<&Leaf> = trees.iter().flat_map(|t| &t.leaves).collect();
        let mut b = Builder {
            tris: Vec::new(),
            mat: Vec::new(),
            normals: Vec::new(),
            uv: Vec::new(),
            materials: Vec::new(),
        };
        let n_apples = apples.len() as i32;
        let mut next_id = n_apples;
        let mut apple_bvhs = Vec::with_capacity(apples.len());
        for (i, a) in apples.iter().enumerate() {
            let (v, f) = a.mesh(APPLE_RINGS, APPLE_SEGMENTS);
            let first = b.tris.len();
            b.add_mesh(
                &v,
                None,
                &f,
                Material {
                    class: Class::Apple,
                    instance: i as i32,
                    surface: Surface::Apple(i),
                },
            );
            apple_bvhs.push(Bvh::build(b.tris[first..].to_vec()));
        }
        for br in branches.iter().copied() {
            let (sides, tint, texture) = match br.kind {
                BranchKind::Trunk => (14, [0.34, 0.28, 0.22], 0.9),
                BranchKind::Scaffold => (10, [0.38, 0.29, 0.21], 0.6),
                BranchKind::Twig => (6, [0.42, 0.26, 0.16], 0.25),
                BranchKind::Stalk => (5, [0.40, 0.33, 0.16], 0.1),
            };
            let (v, f) = tube(&br.points, &br.radii, sides);
            b.add_mesh(
                &v,
                None,
                &f,
                Material {
                    class: Class::Branch,
                    instance: next_id,
                    surface: Surface::Bark { tint, texture },
                },
            );
            next_id += 1;
        }
        for leaf in leaves.iter().copied() {
            let (v, uv, f) = leaf.mesh();
            b.add_mesh(
                &v,
                Some(&uv),
                &f,
                Material {
                    class: Class::Leaf,
                    instance: next_id,
                    surface: Surface::Leaf {
                        upper: leaf.upper,
                        lower: leaf.lower,
                    },
                },
            );
            next_id += 1;
        }
        // Ground: a 30 m × 30 m patch, subdivided so that it is not one huge triangle.
        let g = 15.0;
        let cells = 10;
        let mut gv = Vec::new();
        for i in 0..=cells {
            for j in 0..=cells {
                let x = -g + 2.0 * g * i as f64 / cells as f64;
                let y = -g + 2.0 * g * j as f64 / cells as f64;
                gv.push([x, y, 0.0]);
            }
        }
        let mut gf = Vec::new();
        for i in 0..cells {
            for j in 0..cells {
                let a = (i * (cells + 1) + j) as u32;
                let c = a + (cells + 1) as u32;
                gf.push([a, c, c + 1]);
                gf.push([a, c + 1, a + 1]);
            }
        }
        b.add_mesh(
            &gv,
            None,
            &gf,
            Material {
                class: Class::Other,
                instance: next_id,
                surface: Surface::Ground,
            },
        );
        next_id += 1;
        // A square trellis post, 8 cm, 2.6 m tall.
        let (pv, pf) = tube(
            &[[post_x, 0.0, -0.1], [post_x, 0.0, 2.6]],
            &[0.055, 0.055],
            4,
        );
        b.add_mesh(
            &pv,
            None,
            &pf,
            Material {
                class: Class::Other,
                instance: next_id,
                surface: Surface::Post,
            },
        );
        let bvh = Bvh::build(b.tris);
        Scene {
            bvh,
            tri_material: b.mat,
            tri_normals: b.normals,
            tri_uv: b.uv,
            materials: b.materials,
            leaf_count: leaves.len(),
            branch_count: branches.len(),
            apples,
            apple_bvhs,
            noise_seed,
        }
    }

    /// Material of a hit.
    pub fn material(&self, hit: &Hit) -> &Material {
        &self.materials[self.tri_material[hit.triangle] as usize]
    }

    /// Interpolated unit shading normal at a hit.
    pub fn shading_normal(&self, hit: &Hit) -> V3 {
        let n = &self.tri_normals[hit.triangle];
        let w = 1.0 - hit.u - hit.v;
        normalize(add(
            add(scale(n[0], w), scale(n[1], hit.u)),
            scale(n[2], hit.v),
        ))
    }

    /// Unit geometric normal of the hit triangle (counter-clockwise orientation).
    pub fn geometric_normal(&self, hit: &Hit) -> V3 {
        let t = &self.bvh.triangles()[hit.triangle];
        normalize(cross(sub(t[1], t[0]), sub(t[2], t[0])))
    }

    /// Albedo at a hit point `p`; `front` tells whether the ray saw the side the triangle's
    /// normal points to (a leaf's upper side).
    pub fn albedo(&self, hit: &Hit, p: V3, front: bool) -> V3 {
        let m = self.material(hit);
        let seed = self.noise_seed ^ (m.instance as u64).wrapping_mul(0x9E37_79B9);
        match &m.surface {
            Surface::Apple(i) => self.apples[*i].albedo(p),
            Surface::Bark { tint, texture } => {
                // Furrows: noise stretched along z (bark ridges run along the axis for the trunk).
                let q = [p[0] * 90.0, p[1] * 90.0, p[2] * 12.0];
                let furrow = value_noise(seed, q);
                let blotch = fbm(seed ^ 0x33, p, 15.0);
                let k =
                    1.0 - texture * (0.45 * smoothstep(0.55, 0.85, furrow)) + 0.25 * (blotch - 0.5);
                let lichen = smoothstep(0.72, 0.9, blotch) * texture * 0.5;
                lerp(scale(*tint, k), [0.45, 0.48, 0.36], lichen)
            }
            Surface::Leaf { upper, lower } => {
                let uv = &self.tri_uv[hit.triangle];
                let w0 = 1.0 - hit.u - hit.v;
                let s = w0 * uv[0][0] + hit.u * uv[1][0] + hit.v * uv[2][0];
                let w = w0 * uv[0][1] + hit.u * uv[1][1] + hit.v * uv[2][1];
                let noise = value_noise(seed, scale(p, 300.0));
                Leaf::albedo(*upper, *lower, front, s, w, noise)
            }
            Surface::Ground => {
                let grass = fbm(self.noise_seed ^ 0x99, p, 3.0);
                let fine = value_noise(self.noise_seed ^ 0x98, scale(p, 80.0));
                let soil = [0.36, 0.30, 0.22];
                let green = [0.30, 0.40, 0.16];
                scale(
                    lerp(soil, green, smoothstep(0.35, 0.65, grass)),
                    0.8 + 0.4 * fine,
                )
            }
            Surface::Post => {
                let grain = value_noise(seed, [p[0] * 60.0, p[1] * 60.0, p[2] * 4.0]);
                scale([0.48, 0.44, 0.38], 0.85 + 0.3 * grain)
            }
        }
    }
}
