//! Peer check of coloured ICP ([`pomona::registration::registration_colored_icp`]) against
//! Open3D 0.20 `registration_colored_icp` on the same pair from the same start: a painted
//! unit sphere and the same sphere turned by 10° about its symmetry axis, sampled on another
//! lattice (point-to-plane ICP cannot see that turn, the colour can). Skips with a notice when
//! python3 or open3d is absent.

use pomona::registration::{
    Axis, ColoredIcpParams, ColoredTarget, IDENTITY, IcpCriteria, color_gradients,
    registration_colored_icp, rotation_angle_deg, transform_point,
};
use pomona::search::{NeighborIndex, Search};
use std::io::Write;
use std::process::Command;

fn paint(x: &[f64; 3]) -> f64 {
    let lon = x[1].atan2(x[0]);
    let r = (x[0] * x[0] + x[1] * x[1]).sqrt();
    0.5 + 0.3 * (3.0 * lon).sin() * r + 0.1 * (2.0 * lon + 3.0 * x[2]).cos()
}

fn sphere(n: usize, offset: f64) -> Vec<[f64; 3]> {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..n)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
            let r = (1.0 - z * z).sqrt();
            let phi = golden * i as f64 + offset;
            [r * phi.cos(), r * phi.sin(), z]
        })
        .collect()
}

const SCRIPT: &str = r#"
import sys, json, numpy as np, open3d as o3d
reg = o3d.pipelines.registration
def load(p):
    a = np.loadtxt(p)
    c = o3d.geometry.PointCloud()
    c.points = o3d.utility.Vector3dVector(a[:, 0:3])
    c.normals = o3d.utility.Vector3dVector(a[:, 3:6])
    c.colors = o3d.utility.Vector3dVector(np.repeat(a[:, 6:7], 3, axis=1))
    return c
src, tgt = load(sys.argv[1]), load(sys.argv[2])
T = np.eye(4)
for dist, it in [(0.1, 50), (0.05, 30)]:
    r = reg.registration_colored_icp(src, tgt, dist, T,
        reg.TransformationEstimationForColoredICP(lambda_geometric=0.968),
        reg.ICPConvergenceCriteria(relative_fitness=1e-6, relative_rmse=1e-6, max_iteration=it))
    T = np.asarray(r.transformation)
print(json.dumps({"T": T.tolist(), "fitness": r.fitness}))
"#;

#[test]
fn colored_icp_matches_open3d_on_a_turned_painted_sphere() {
    let have = Command::new("python3")
        .args(["-c", "import open3d"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !have {
        eprintln!("colored_icp_peer: skipped, python3 with open3d is not available");
        return;
    }
    let src = sphere(6000, 0.0);
    let src_i: Vec<f64> = src.iter().map(paint).collect();
    let turn = Axis {
        point: [0.0; 3],
        direction: [0.0, 0.0, 1.0],
    };
    let truth = turn.rotation(10f64.to_radians());
    let back = turn.rotation(-10f64.to_radians());
    let tgt = sphere(6100, 0.3);
    let tgt_i: Vec<f64> = tgt
        .iter()
        .map(|x| paint(&transform_point(&back, x)))
        .collect();
    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str, p: &[[f64; 3]], i: &[f64]| {
        let path = dir.path().join(name);
        let mut f = std::io::BufWriter::new(std::fs::File::create(&path).unwrap());
        for (x, v) in p.iter().zip(i) {
            // The unit sphere's normal is the point itself.
            writeln!(
                f,
                "{:.17e} {:.17e} {:.17e} {:.17e} {:.17e} {:.17e} {:.17e}",
                x[0], x[1], x[2], x[0], x[1], x[2], v
            )
            .unwrap();
        }
        path
    };
    let (ps, pt) = (
        write("src.txt", &src, &src_i),
        write("tgt.txt", &tgt, &tgt_i),
    );
    let out = Command::new("python3")
        .args(["-c", SCRIPT])
        .arg(&ps)
        .arg(&pt)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "open3d failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let mut peer = IDENTITY;
    for (i, row) in peer.iter_mut().enumerate() {
        for (j, x) in row.iter_mut().enumerate() {
            *x = v["T"][i][j].as_f64().unwrap();
        }
    }
    let index = NeighborIndex::new(&tgt).unwrap();
    let mut t = IDENTITY;
    for (dist, it) in [(0.1, 50), (0.05, 30)] {
        let grads = color_gradients(
            &tgt,
            &tgt,
            &tgt_i,
            &index,
            Search::Hybrid {
                radius: 2.0 * dist,
                max_nn: 30,
            },
        )
        .unwrap();
        let target = ColoredTarget {
            positions: &tgt,
            normals: &tgt,
            intensity: &tgt_i,
            gradients: &grads,
            index: &index,
        };
        t = registration_colored_icp(
            &src,
            &src_i,
            &target,
            &ColoredIcpParams {
                max_correspondence_distance: dist,
                init: t,
                criteria: IcpCriteria {
                    max_iteration: it,
                    ..Default::default()
                },
                ..Default::default()
            },
        )
        .unwrap()
        .transformation;
    }
    let ours_vs_peer = rotation_angle_deg(&t, &peer);
    let shift = (0..3)
        .map(|i| (t[i][3] - peer[i][3]).powi(2))
        .sum::<f64>()
        .sqrt();
    println!(
        "ours {:.5}° from the truth, Open3D {:.5}° from the truth, ours vs Open3D {ours_vs_peer:.2e}°, translation {shift:.2e}",
        rotation_angle_deg(&t, &truth),
        rotation_angle_deg(&peer, &truth)
    );
    // Same algorithm, same data and start: only the summation order differs (Open3D reduces
    // in parallel), so the fixpoints agree to far below the turn's own recovery error.
    assert!(ours_vs_peer < 1e-3 && shift < 1e-5, "{t:?} vs {peer:?}");
}
