//! Poisson speed against Open3D (issue 8 item 7): our screened Poisson at depth 8 and Open3D
//! 0.20's `create_from_point_cloud_poisson` (depth 8, 2 threads) on the same oriented points,
//! in the same sitting, and their ratio.
//!
//! Input: 190,000 seeded area-weighted samples of the YCB plastic apple
//! (`../shared/data/real/ycb/plastic_apple/textured.obj`) with their true face normals, written
//! as a binary PLY to a temporary folder so both tools read the same numbers. Without
//! ../shared the bench prints a notice and does nothing. `REPEAT` (default 3) sets the number of
//! timed runs per tool (median reported); `POISSON_POINTS` changes the sample count.

use pomona::cloud::PointCloud;
use pomona::reconstruct::metrics::{mesh_stats, sample_surface_faces};
use pomona::reconstruct::{PoissonParams, poisson_reconstruct};
use std::path::Path;
use std::process::Command;
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared");
    let obj = root.join("data/real/ycb/plastic_apple/textured.obj");
    if !obj.exists() {
        eprintln!("poisson bench: skipped, {obj:?} is absent");
        return;
    }
    let repeat: usize = std::env::var("REPEAT")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(3);
    let n: usize = std::env::var("POISSON_POINTS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(190_000);
    let truth = pomona::io::read_mesh(&obj)
        .expect("apple mesh")
        .welded_by_position()
        .0;
    // Samples with the true normal of the face each falls on.
    let (pts, faces) = sample_surface_faces(&truth, n, 190).expect("samples");
    let normals: Vec<[f64; 3]> = faces
        .iter()
        .map(|&f| face_normal(&truth, f as usize))
        .collect();
    let dir = tempfile::tempdir().expect("temp dir");
    let ply = dir.path().join("apple_190k.ply");
    let mut cloud = PointCloud::from_positions(pts.clone());
    cloud.normals = Some(normals.clone());
    pomona::io::write_cloud(&ply, &cloud).expect("write PLY");
    // Read back what Open3D will read (the PLY stores f32 or f64 as the writer chose).
    let back = pomona::io::read_cloud(&ply).expect("read PLY");
    let (pts, normals) = (back.positions, back.normals.expect("normals"));

    let params = PoissonParams::default();
    let mut ours = Vec::new();
    let mut last = None;
    for _ in 0..repeat {
        let t = Instant::now();
        let r = poisson_reconstruct(&pts, &normals, &params).expect("poisson");
        ours.push(t.elapsed().as_secs_f64());
        last = Some(r);
    }
    let r = last.expect("one run");
    let st = mesh_stats(&r.mesh);
    let t_ours = median(ours.clone());
    println!(
        "pomona poisson depth 8, {} points: median {:.3} s of {:?} ({:?}); {} v / {} f, watertight {}, V {:.3} cm³ (true {:.3})",
        pts.len(),
        t_ours,
        ours,
        r.timings,
        st.vertices,
        st.faces,
        st.watertight,
        st.volume * 1e6,
        truth.volume() * 1e6
    );
    let script = root.join("peers/o3d_poisson.py");
    let out = Command::new("python3")
        .arg(&script)
        .arg(&ply)
        .args([
            "--depth",
            "8",
            "--threads",
            "2",
            "--repeat",
            &repeat.to_string(),
        ])
        .output();
    match out {
        Ok(o) if o.status.success() => {
            let text = String::from_utf8_lossy(&o.stdout);
            let json: serde_json::Value = match serde_json::from_str(text.trim()) {
                Ok(v) => v,
                Err(e) => {
                    println!("open3d: unreadable output ({e}): {text}");
                    return;
                }
            };
            let t_o3d = json["time_s"].as_f64().unwrap_or(f64::NAN);
            println!(
                "open3d 0.20 poisson depth 8 ({} threads): median {:.3} s of {}; {} v / {} f",
                json["threads"], t_o3d, json["times_s"], json["vertices"], json["triangles"]
            );
            println!("open3d / pomona = {:.2}", t_o3d / t_ours);
        }
        Ok(o) => println!(
            "open3d: failed ({}): {}",
            o.status,
            String::from_utf8_lossy(&o.stderr)
        ),
        Err(e) => println!("open3d: could not run python3 ({e}); is the peer installed?"),
    }
}

/// Unit normal of face `f` (counter-clockwise, outward).
fn face_normal(mesh: &pomona::mesh::TriangleMesh, f: usize) -> [f64; 3] {
    let [a, b, c] = mesh.faces[f].map(|i| mesh.vertices[i as usize]);
    let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let v = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
    let n = [
        u[1] * v[2] - u[2] * v[1],
        u[2] * v[0] - u[0] * v[2],
        u[0] * v[1] - u[1] * v[0],
    ];
    let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt().max(1e-300);
    n.map(|x| x / l)
}
