//! OBJ reader and writer: every index form, typed errors with line numbers, lossless round trips
//! of every `.obj` under ../shared/data/real, and the YCB apple's welded topology, volume and
//! area against the oracle `oracles/c_ycb/apple/mesh_gt.json`.

mod common;

use pomona::io::obj::{ObjCorner, read_mesh, read_obj, write_mesh, write_obj};
use pomona::{Error, TriangleMesh};
use std::path::{Path, PathBuf};

fn p() -> &'static Path {
    Path::new("test.obj")
}

fn malformed_line(text: &str) -> String {
    match read_obj(p(), text.as_bytes()) {
        Err(Error::Malformed { detail, .. }) => detail,
        other => panic!("expected Malformed for {text:?}, got {other:?}"),
    }
}

#[test]
fn every_index_form_and_fan_triangulation() {
    let text = "# a quad and a pentagon\no cube\ng side\ns 1\n\
        v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0.5 2 0\n\
        vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n\
        vn 0 0 1\n\
        f 1 2 3 4\n\
        f 1/1 2/2 3/3\n\
        f 1//1 2//1 3//1\n\
        f 1/1/1 2/2/1 3/3/1\n\
        f -5/-4/-1 -4/-3/-1 -3/-2/-1 -1/-1/-1 4/4/1\n";
    let m = read_obj(p(), text.as_bytes()).unwrap();
    assert_eq!(m.positions.len(), 5);
    assert_eq!(m.texcoords.len(), 4);
    assert_eq!(m.normals.len(), 1);
    // quad → 2, three triangles, pentagon → 3.
    assert_eq!(m.triangles.len(), 2 + 3 + 3);
    let c = |v, vt, vn| ObjCorner { v, vt, vn };
    assert_eq!(
        m.triangles[0],
        [c(0, None, None), c(1, None, None), c(2, None, None)]
    );
    assert_eq!(
        m.triangles[1],
        [c(0, None, None), c(2, None, None), c(3, None, None)]
    );
    assert_eq!(m.triangles[2][1], c(1, Some(1), None));
    assert_eq!(m.triangles[3][2], c(2, None, Some(0)));
    assert_eq!(m.triangles[4][0], c(0, Some(0), Some(0)));
    // Negative indices are relative to the elements defined so far; fan around corner 0.
    assert_eq!(
        m.triangles[5],
        [
            c(0, Some(0), Some(0)),
            c(1, Some(1), Some(0)),
            c(2, Some(2), Some(0))
        ]
    );
    assert_eq!(
        m.triangles[7],
        [
            c(0, Some(0), Some(0)),
            c(4, Some(3), Some(0)),
            c(3, Some(3), Some(0))
        ]
    );
    let mesh = read_mesh(p(), text.as_bytes()).unwrap();
    assert_eq!(mesh.faces.len(), 8);
    assert_eq!(mesh.faces[7], [0, 4, 3]);
}

#[test]
fn bad_values_are_typed_errors_naming_the_line() {
    let d = malformed_line("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n");
    assert!(d.contains("line 4") && d.contains("out of range"), "{d}");
    let d = malformed_line("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 0\n");
    assert!(d.contains("line 4") && d.contains("index 0"), "{d}");
    let d = malformed_line("v 0 0 0\nv 1 0 0\nf -3 1 2\n");
    assert!(d.contains("line 3"), "{d}");
    let d = malformed_line("v 0 0 0\nv 1 x 0\n");
    assert!(d.contains("line 2") && d.contains("not a number"), "{d}");
    let d = malformed_line("\n\nv 0 NaN 0\n");
    assert!(d.contains("line 3") && d.contains("not finite"), "{d}");
    let d = malformed_line("v inf 0 0\n");
    assert!(d.contains("line 1"), "{d}");
    let d = malformed_line("v 0 0\n");
    assert!(d.contains("line 1"), "{d}");
    let d = malformed_line("v 0 0 0\nv 1 0 0\nf 1 2\n");
    assert!(d.contains("line 3") && d.contains("corners"), "{d}");
    let d = malformed_line("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1/1 2 3\n");
    assert!(d.contains("line 4") && d.contains("texture"), "{d}");
    let d = malformed_line("v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//a 2//1 3//1\n");
    assert!(d.contains("line 5") && d.contains("not an integer"), "{d}");
    let d = malformed_line("vn 0 0\n");
    assert!(d.contains("line 1"), "{d}");
    assert!(matches!(
        read_obj(p(), b"v 0 0 0\xff\n"),
        Err(Error::Malformed { .. })
    ));
}

#[test]
fn plain_mesh_round_trips_with_normals_and_colours() {
    let mesh = TriangleMesh {
        vertices: vec![
            [0.1, -0.2, 1e-7],
            [1.0 / 3.0, 2.0, 3.0],
            [-0.0, 5e300, 7.25],
        ],
        faces: vec![[0, 1, 2], [2, 1, 0]],
        vertex_normals: Some(vec![[0.0, 0.0, 1.0], [0.6, 0.8, 0.0], [1.0, 0.0, 0.0]]),
        vertex_colors: Some(vec![[0.5, 0.25, 1.0], [0.0, 0.1, 0.2], [1.0, 1.0, 1.0]]),
    };
    let mut buf = Vec::new();
    write_mesh(p(), &mut buf, &mesh).unwrap();
    let back = read_mesh(p(), &buf).unwrap();
    assert_eq!(back, mesh);
}

fn obj_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    let mut entries: Vec<_> = rd.flatten().map(|e| e.path()).collect();
    entries.sort();
    for e in entries {
        if e.is_dir() {
            obj_files(&e, out);
        } else if e.extension().is_some_and(|x| x.eq_ignore_ascii_case("obj")) {
            out.push(e);
        }
    }
}

#[test]
fn every_real_obj_round_trips_losslessly() {
    let Some(shared) = common::shared_dir("every_real_obj_round_trips_losslessly") else {
        return;
    };
    let mut files = Vec::new();
    obj_files(&shared.join("data/real"), &mut files);
    assert!(!files.is_empty(), "no .obj under data/real");
    for f in &files {
        let bytes = std::fs::read(f).unwrap();
        let model = read_obj(f, &bytes).unwrap_or_else(|e| panic!("{e}"));
        assert!(!model.triangles.is_empty(), "{f:?}: no faces");
        // Full model: positions, uv, normals, per-corner indices, materials.
        let mut buf = Vec::new();
        write_obj(f, &mut buf, &model).unwrap();
        let back = read_obj(f, &buf).unwrap();
        assert!(back == model, "{f:?}: model changed on round trip");
        // Plain mesh through the dispatcher-facing pair.
        let mesh = read_mesh(f, &bytes).unwrap();
        let mut buf = Vec::new();
        write_mesh(f, &mut buf, &mesh).unwrap();
        let again = read_mesh(f, &buf).unwrap();
        assert!(again == mesh, "{f:?}: mesh changed on round trip");
        // The YCB textured meshes reference their texture through the .mtl.
        if let Some(tex) = model.diffuse_texture() {
            assert!(tex.exists(), "{f:?}: map_Kd {tex:?} does not exist");
        }
        let topo = mesh.welded_by_position().0.topology();
        eprintln!(
            "{}: {} v, {} vt, {} vn, {} triangles, texture {:?}, welded {topo:?}",
            f.display(),
            model.positions.len(),
            model.texcoords.len(),
            model.normals.len(),
            model.triangles.len(),
            model.diffuse_texture().and_then(|t| t.file_name())
        );
    }
}

#[test]
fn ycb_apple_welded_topology_volume_and_area_match_mesh_gt() {
    let Some(shared) =
        common::shared_dir("ycb_apple_welded_topology_volume_and_area_match_mesh_gt")
    else {
        return;
    };
    let obj = shared.join("data/real/ycb/plastic_apple/textured.obj");
    let gt: serde_json::Value = serde_json::from_slice(
        &std::fs::read(shared.join("oracles/c_ycb/apple/mesh_gt.json")).unwrap(),
    )
    .unwrap();
    let g = &gt["mesh"];
    let model = read_obj(&obj, &std::fs::read(&obj).unwrap()).unwrap();
    assert_eq!(
        model.texcoords.len(),
        8394,
        "seams split the texture coordinates"
    );
    let tex = model
        .diffuse_texture()
        .expect("map_Kd through textured.obj.mtl");
    assert_eq!(tex.file_name().unwrap(), "texture_map.png");
    let (welded, remap) = model.to_mesh().welded_by_position();
    assert_eq!(remap.len(), model.positions.len());
    assert_eq!(
        welded.vertices.len() as u64,
        g["n_vertices"].as_u64().unwrap()
    );
    assert_eq!(
        welded.faces.len() as u64,
        g["n_triangles"].as_u64().unwrap()
    );
    let topo = welded.topology();
    assert!(topo.is_watertight(), "{topo:?}");
    assert_eq!(
        topo.euler_characteristic(),
        g["euler_characteristic"].as_i64().unwrap()
    );
    let (v_gt, a_gt) = (
        g["volume_m3"].as_f64().unwrap(),
        g["area_m2"].as_f64().unwrap(),
    );
    let (v, a) = (welded.volume(), welded.area());
    eprintln!(
        "YCB apple: V = {v:.15e} m³ (oracle {v_gt:.15e}, rel {:.1e}), A = {a:.15e} m² (oracle {a_gt:.15e}, rel {:.1e})",
        (v - v_gt) / v_gt,
        (a - a_gt) / a_gt
    );
    assert!(((v - v_gt) / v_gt).abs() < 1e-9, "volume {v} vs {v_gt}");
    assert!(((a - a_gt) / a_gt).abs() < 1e-9, "area {a} vs {a_gt}");
}

#[test]
fn welding_merges_seam_duplicates_and_volume_is_the_cube_oracle() {
    // A unit cube whose top face is split off with duplicated vertices (a texture seam).
    let v = |x: f64, y: f64, z: f64| [x, y, z];
    let mut vertices = vec![
        v(0., 0., 0.),
        v(1., 0., 0.),
        v(1., 1., 0.),
        v(0., 1., 0.),
        v(0., 0., 1.),
        v(1., 0., 1.),
        v(1., 1., 1.),
        v(0., 1., 1.),
    ];
    let mut faces: Vec<[u32; 3]> = vec![
        [0, 2, 1],
        [0, 3, 2],
        [0, 1, 5],
        [0, 5, 4],
        [1, 2, 6],
        [1, 6, 5],
        [2, 3, 7],
        [2, 7, 6],
        [3, 0, 4],
        [3, 4, 7],
    ];
    vertices.extend([v(0., 0., 1.), v(1., 0., 1.), v(1., 1., 1.), v(0., 1., 1.)]);
    faces.extend([[8, 9, 10], [8, 10, 11]]);
    let seam = TriangleMesh {
        vertices,
        faces,
        ..Default::default()
    };
    assert!(
        !seam.topology().is_watertight(),
        "the split cube has boundary edges"
    );
    let (w, _) = seam.welded_by_position();
    assert_eq!(w.vertices.len(), 8);
    let t = w.topology();
    assert!(t.is_watertight() && t.is_closed(), "{t:?}");
    assert!(!seam.topology().is_closed());
    assert_eq!(t.euler_characteristic(), 2);
    assert!((w.volume() - 1.0).abs() < 1e-15);
    assert!((w.area() - 6.0).abs() < 1e-15);
    // Reversing every face flips the signed volume.
    let rev = TriangleMesh {
        faces: w.faces.iter().map(|f| [f[0], f[2], f[1]]).collect(),
        ..w.clone()
    };
    assert!((rev.volume() + 1.0).abs() < 1e-15);
}
