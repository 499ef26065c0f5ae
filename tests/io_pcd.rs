//! PCD reader and writer: every real PCD in ../shared reads with its header's point count and
//! round-trips through all three of our encodings with nothing lost; organised Kinect clouds
//! follow the NaN policy (checked against the b_rgbgrow oracle's organised-index map); lying,
//! truncated and corrupt files give typed errors naming the file; LZF follows liblzf's format.

mod common;

use pomona::Error;
use pomona::cloud::{Organization, PointCloud, ScalarField, ScalarKind};
use pomona::io::pcd::{self, PcdEncoding, PcdWriteOptions, lzf};
use pomona::io::{NanPolicy, ReadOptions};
use std::path::{Path, PathBuf};
use std::time::Instant;

const ENCODINGS: [PcdEncoding; 3] = [
    PcdEncoding::Ascii,
    PcdEncoding::Binary,
    PcdEncoding::BinaryCompressed,
];

fn keep() -> ReadOptions {
    ReadOptions {
        nan: NanPolicy::Keep,
        ..Default::default()
    }
}

fn read(path: &Path, opts: &ReadOptions) -> pomona::Result<PointCloud> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{path:?}: {e}"));
    pcd::read_cloud(path, &bytes, opts)
}

fn parse(name: &str, bytes: &[u8], opts: &ReadOptions) -> pomona::Result<PointCloud> {
    pcd::read_cloud(Path::new(name), bytes, opts)
}

fn encode(cloud: &PointCloud, encoding: PcdEncoding, orientation: [f64; 4]) -> Vec<u8> {
    let mut out = Vec::new();
    pcd::write_cloud_with(
        Path::new("mem.pcd"),
        &mut out,
        cloud,
        &PcdWriteOptions {
            encoding,
            viewpoint_orientation: orientation,
        },
    )
    .unwrap_or_else(|e| panic!("writing {encoding:?}: {e}"));
    out
}

fn same(a: f64, b: f64) -> bool {
    a == b || (a.is_nan() && b.is_nan())
}

/// Every attribute equal (NaN equals NaN); `viewpoint` None ≡ the PCD default (0, 0, 0).
fn assert_same_cloud(a: &PointCloud, b: &PointCloud, what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: point count");
    let v3 = |x: &[[f64; 3]], y: &[[f64; 3]], name: &str| {
        for (i, (p, q)) in x.iter().zip(y).enumerate() {
            assert!(
                (0..3).all(|k| same(p[k], q[k])),
                "{what}: {name} row {i}: {p:?} vs {q:?}"
            );
        }
    };
    v3(&a.positions, &b.positions, "positions");
    assert_eq!(
        a.colors.is_some(),
        b.colors.is_some(),
        "{what}: colours present"
    );
    if let (Some(x), Some(y)) = (&a.colors, &b.colors) {
        v3(x, y, "colours");
    }
    assert_eq!(
        a.normals.is_some(),
        b.normals.is_some(),
        "{what}: normals present"
    );
    if let (Some(x), Some(y)) = (&a.normals, &b.normals) {
        v3(x, y, "normals");
    }
    assert_eq!(
        a.curvature.is_some(),
        b.curvature.is_some(),
        "{what}: curvature"
    );
    if let (Some(x), Some(y)) = (&a.curvature, &b.curvature) {
        assert!(
            x.iter().zip(y).all(|(p, q)| same(*p, *q)),
            "{what}: curvature values"
        );
    }
    assert_eq!(a.labels, b.labels, "{what}: labels");
    assert_eq!(a.instances, b.instances, "{what}: instances");
    assert_eq!(a.fields.len(), b.fields.len(), "{what}: extra field count");
    for (f, g) in a.fields.iter().zip(&b.fields) {
        assert_eq!((&f.name, f.kind), (&g.name, g.kind), "{what}: extra field");
        assert!(
            f.values.iter().zip(&g.values).all(|(p, q)| same(*p, *q)),
            "{what}: field {} values",
            f.name
        );
    }
    assert_eq!(a.organization, b.organization, "{what}: organisation");
    assert_eq!(a.source_index, b.source_index, "{what}: source_index");
    assert_eq!(a.position_kind, b.position_kind, "{what}: position kind");
    assert_eq!(
        a.viewpoint.unwrap_or([0.0; 3]),
        b.viewpoint.unwrap_or([0.0; 3]),
        "{what}: viewpoint"
    );
}

fn pcd_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let mut entries: Vec<_> = entries.filter_map(|e| e.ok()).map(|e| e.path()).collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            pcd_files(&p, out);
        } else if p.extension().is_some_and(|e| e.eq_ignore_ascii_case("pcd")) {
            out.push(p);
        }
    }
}

#[test]
fn every_real_pcd_reads_with_header_count_and_round_trips_losslessly() {
    let Some(shared) = common::shared_dir("every_real_pcd_reads") else {
        return;
    };
    let mut files = Vec::new();
    pcd_files(&shared.join("data/real"), &mut files);
    assert!(
        files.len() >= 20,
        "expected the 23 real PCDs, found {}",
        files.len()
    );
    for path in &files {
        let bytes = std::fs::read(path).expect("read");
        let header = pcd::read_header(path, &bytes).unwrap_or_else(|e| panic!("{e}"));
        let cloud = pcd::read_cloud(path, &bytes, &keep()).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(cloud.len(), header.points, "{path:?}: Keep holds POINTS");
        assert_eq!(header.points, header.width * header.height, "{path:?}");
        assert_eq!(cloud.organization.is_some(), header.height > 1, "{path:?}");
        // Default policy: organised clouds lose exactly their non-finite pixels.
        let finite = cloud
            .positions
            .iter()
            .filter(|p| p.iter().all(|v| v.is_finite()))
            .count();
        match parse("x.pcd", &bytes, &ReadOptions::default()) {
            Ok(auto) => assert_eq!(auto.len(), finite, "{path:?}: Auto keeps finite points"),
            Err(e) => panic!("{path:?}: default read failed: {e}"),
        }
        for enc in ENCODINGS {
            let out = encode(&cloud, enc, header.viewpoint_orientation);
            let back_header = pcd::read_header(Path::new("mem.pcd"), &out).expect("header");
            assert_eq!(
                back_header.viewpoint_orientation,
                header.viewpoint_orientation
            );
            assert_eq!(back_header.encoding, enc);
            let back = parse("mem.pcd", &out, &keep()).unwrap_or_else(|e| panic!("{e}"));
            assert_same_cloud(&cloud, &back, &format!("{path:?} via {enc:?}"));
        }
    }
}

#[test]
fn same_cloud_in_different_files_and_encodings_agrees() {
    let Some(shared) = common::shared_dir("same_cloud_in_different_files") else {
        return;
    };
    let t = shared.join("data/real/pcl/test");
    // milk.pcd (xyz) and milk_color.pcd (xyz + rgba U) hold the same points.
    let milk = read(&t.join("milk.pcd"), &keep()).expect("milk");
    let milk_color = read(&t.join("milk_color.pcd"), &keep()).expect("milk_color");
    assert_eq!(milk.positions, milk_color.positions);
    let colors = milk_color.colors.as_ref().expect("milk_color has colours");
    assert!(colors.iter().any(|c| c != &colors[0]), "colours vary");
    // bun0.pcd (ascii, 8-10 digits, normals) and bunny.pcd (ascii v0.5, 5 digits): same f32 xyz.
    let bun0 = read(&t.join("bun0.pcd"), &keep()).expect("bun0");
    let bunny = read(&t.join("bunny.pcd"), &keep()).expect("bunny");
    assert_eq!(bun0.len(), 397);
    let max_diff = bun0
        .positions
        .iter()
        .zip(&bunny.positions)
        .flat_map(|(p, q)| (0..3).map(move |k| (p[k] - q[k]).abs()))
        .fold(0.0f64, f64::max);
    assert!(max_diff < 1e-6, "bun0 vs bunny differ by {max_diff}");
    assert!(bunny.viewpoint.is_none() && bun0.viewpoint == Some([0.0; 3]));
    // rgba packed as U (milk_color) → our rgb packed as F (binary) and as U (ascii): same colours.
    for enc in ENCODINGS {
        let out = encode(&milk_color, enc, [1.0, 0.0, 0.0, 0.0]);
        let text = String::from_utf8_lossy(&out[..out.len().min(400)]).to_string();
        let expect_type = if enc == PcdEncoding::Ascii {
            "TYPE F F F U"
        } else {
            "TYPE F F F F"
        };
        assert!(
            text.contains("FIELDS x y z rgb\n") && text.contains(expect_type),
            "{text}"
        );
        let back = parse("m.pcd", &out, &keep()).expect("read back");
        assert_eq!(back.colors, milk_color.colors, "{enc:?}");
    }
    // rgb packed as F (office1) read in all three encodings: identical.
    let office = read(&t.join("office1.pcd"), &keep()).expect("office1");
    let decoded: Vec<PointCloud> = ENCODINGS
        .iter()
        .map(|&e| parse("o.pcd", &encode(&office, e, [0.0, 1.0, 0.0, 0.0]), &keep()).expect("o"))
        .collect();
    assert_same_cloud(&decoded[0], &decoded[1], "office1 ascii vs binary");
    assert_same_cloud(&decoded[1], &decoded[2], "office1 binary vs compressed");
}

#[test]
fn padding_field_is_skipped() {
    let Some(shared) = common::shared_dir("padding_field_is_skipped") else {
        return;
    };
    let path = shared.join("data/real/pcl-data/tutorials/template_alignment/object_template_0.pcd");
    let header = pcd::read_header(&path, &std::fs::read(&path).expect("read")).expect("header");
    let pad = header
        .fields
        .iter()
        .find(|f| f.name == "_")
        .expect("a `_` field");
    assert_eq!((pad.size, pad.count), (1, 4));
    let cloud = read(&path, &ReadOptions::default()).expect("read");
    assert_eq!(cloud.len(), 1397);
    assert!(
        cloud.fields.is_empty() && cloud.colors.is_none(),
        "padding carries no data"
    );
    // First data row: "-0.15265 0.0388 0.691 0 0 128 63".
    assert_eq!(
        cloud.positions[0],
        [-0.15265f32 as f64, 0.0388f32 as f64, 0.691f32 as f64]
    );
    assert_eq!(cloud.position_kind, Some(ScalarKind::F32));
}

/// Reads `input_finite.ply` of the b_rgbgrow oracle (binary LE: float x y z, uchar r g b).
fn oracle_ply(path: &Path) -> (Vec<[f32; 3]>, Vec<[u8; 3]>) {
    let bytes = std::fs::read(path).expect("oracle ply");
    let end = bytes
        .windows(11)
        .position(|w| w == b"end_header\n")
        .expect("end_header")
        + 11;
    let head = String::from_utf8_lossy(&bytes[..end]);
    assert!(head.contains("format binary_little_endian 1.0"));
    let props: Vec<&str> = head.lines().filter(|l| l.starts_with("property")).collect();
    assert_eq!(
        props,
        [
            "property float x",
            "property float y",
            "property float z",
            "property uchar red",
            "property uchar green",
            "property uchar blue"
        ]
    );
    let n: usize = head
        .lines()
        .find_map(|l| l.strip_prefix("element vertex "))
        .expect("vertex count")
        .trim()
        .parse()
        .expect("count");
    let body = &bytes[end..];
    assert_eq!(body.len(), n * 15);
    let mut pts = Vec::with_capacity(n);
    let mut cols = Vec::with_capacity(n);
    for r in body.chunks_exact(15) {
        let f = |k: usize| f32::from_le_bytes(r[4 * k..4 * k + 4].try_into().unwrap());
        pts.push([f(0), f(1), f(2)]);
        cols.push([r[12], r[13], r[14]]);
    }
    (pts, cols)
}

#[test]
fn organised_kinect_cloud_keep_and_drop_with_index_map_match_oracle() {
    let Some(shared) = common::shared_dir("organised_kinect_cloud") else {
        return;
    };
    let meta: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(shared.join("oracles/b_rgbgrow/meta.json")).expect("meta"),
    )
    .expect("json");
    let source = meta["source"].as_str().expect("source");
    let path = shared.join(source);
    assert!(
        source.ends_with("region_growing_rgb_tutorial.pcd"),
        "{source}"
    );

    let kept = read(&path, &keep()).expect("Keep");
    assert_eq!(kept.len(), 307_200);
    assert_eq!(
        kept.organization,
        Some(Organization {
            width: 640,
            height: 480
        })
    );
    assert!(kept.source_index.is_none());
    let nan_rows = kept
        .positions
        .iter()
        .filter(|p| p.iter().any(|v| v.is_nan()))
        .count();
    assert!(nan_rows > 0, "the Kinect cloud has no-return pixels");

    for policy in [NanPolicy::Auto, NanPolicy::Drop] {
        let auto = read(
            &path,
            &ReadOptions {
                nan: policy,
                ..Default::default()
            },
        )
        .expect("Auto");
        assert_eq!(
            auto.len() as u64,
            meta["organized"]["n_finite"].as_u64().expect("n_finite")
        );
        assert_eq!(auto.organization, None);
        assert!(auto.first_non_finite().is_none());
        let idx = auto.source_index.as_ref().expect("source_index");
        // Each kept point is the Keep cloud's row source_index[i], and rows are ascending.
        assert!(idx.windows(2).all(|w| w[0] < w[1]));
        for (i, &s) in idx.iter().enumerate() {
            assert_eq!(auto.positions[i], kept.positions[s]);
            assert_eq!(
                auto.colors.as_ref().unwrap()[i],
                kept.colors.as_ref().unwrap()[s]
            );
        }
        assert_eq!(kept.len() - auto.len(), nan_rows);

        // Oracle: orig_index_finite.npy = v·640 + u of each finite point, made by PCL/numpy.
        let (oracle_idx, shape) =
            common::npy_i64(&shared.join("oracles/b_rgbgrow/orig_index_finite.npy"));
        assert_eq!(shape, vec![auto.len()]);
        let ours: Vec<i64> = idx.iter().map(|&i| i as i64).collect();
        assert_eq!(ours, oracle_idx, "source_index vs orig_index_finite.npy");
        // And the oracle's PLY of the finite points: same f32 xyz and u8 colours, row by row.
        let (pts, cols) = oracle_ply(&shared.join("oracles/b_rgbgrow/input_finite.ply"));
        assert_eq!(pts.len(), auto.len());
        let colors = auto.colors.as_ref().expect("colours");
        for i in 0..pts.len() {
            let p = auto.positions[i];
            assert_eq!([p[0] as f32, p[1] as f32, p[2] as f32], pts[i], "row {i}");
            assert_eq!(p[0], f64::from(pts[i][0]), "positions are exact f32 values");
            let c = colors[i].map(pomona::cloud::color_to_u8);
            assert_eq!(c, cols[i], "colour row {i}");
        }
    }
    let err = read(
        &path,
        &ReadOptions {
            nan: NanPolicy::Error,
            ..Default::default()
        },
    )
    .expect_err("Error policy");
    assert!(matches!(err, Error::NonFinite { index: 0, .. }), "{err}");
    assert!(
        err.to_string().contains("region_growing_rgb_tutorial.pcd"),
        "{err}"
    );
}

/// A small unorganised cloud with every attribute and every extra kind.
fn rich_cloud() -> PointCloud {
    let n: usize = 50;
    let kinds = [
        ScalarKind::I8,
        ScalarKind::U8,
        ScalarKind::I16,
        ScalarKind::U16,
        ScalarKind::I32,
        ScalarKind::U32,
        ScalarKind::F32,
        ScalarKind::F64,
    ];
    let mut fields: Vec<ScalarField> = kinds
        .iter()
        .enumerate()
        .map(|(k, &kind)| ScalarField {
            name: format!("f{k}"),
            kind,
            values: (0..n)
                .map(|i| match kind {
                    ScalarKind::I8 => -(i as f64),
                    ScalarKind::F32 => f64::from(i as f32 * 0.37),
                    ScalarKind::F64 => i as f64 * 0.1 + 1e-12,
                    ScalarKind::U32 => 4_000_000_000.0 + i as f64,
                    _ => (i * 3) as f64,
                })
                .collect(),
        })
        .collect();
    // A COUNT 33 descriptor, stored as fpfh_0 … fpfh_32.
    for b in 0..33 {
        fields.push(ScalarField {
            name: format!("fpfh_{b}"),
            kind: ScalarKind::F32,
            values: (0..n).map(|i| f64::from((i * b) as f32 / 7.0)).collect(),
        });
    }
    PointCloud {
        positions: (0..n)
            .map(|i| {
                [
                    i as f64 * 0.1 + 1e-9,
                    -(i as f64) / 3.0,
                    1.0 / (i as f64 + 1.0),
                ]
            })
            .collect(),
        colors: Some(
            (0..n)
                .map(|i| [(i % 256) as f64 / 255.0, 1.0, 0.0])
                .collect(),
        ),
        normals: Some((0..n).map(|i| [0.6, 0.8, i as f64 * 1e-10]).collect()),
        curvature: Some((0..n).map(|i| f64::from(i as f32 / 100.0)).collect()),
        labels: Some((0..n).map(|i| (i % 5) as i32 - 1).collect()),
        instances: Some((0..n).map(|i| i as i32).collect()),
        fields,
        viewpoint: Some([0.5, -1.25, 3.0]),
        position_kind: Some(ScalarKind::F64),
        ..Default::default()
    }
}

#[test]
fn every_attribute_and_count_n_field_round_trips_in_each_encoding() {
    let cloud = rich_cloud();
    for enc in ENCODINGS {
        let out = encode(&cloud, enc, [0.0, 1.0, 0.0, 0.0]);
        let head = String::from_utf8_lossy(&out[..600]).to_string();
        assert!(
            head.contains(" f7 fpfh\n"),
            "COUNT n field written as one: {head}"
        );
        assert!(head.contains("VIEWPOINT 0.5 -1.25 3 0 1 0 0"), "{head}");
        let back = parse("rich.pcd", &out, &keep()).unwrap_or_else(|e| panic!("{enc:?}: {e}"));
        assert_same_cloud(&cloud, &back, &format!("rich via {enc:?}"));
        let h = pcd::read_header(Path::new("rich.pcd"), &out).expect("header");
        let fpfh = h.fields.iter().find(|f| f.name == "fpfh").expect("fpfh");
        assert_eq!(fpfh.count, 33);
        // f64 normals that are not f32-exact are stored as F8; labels with −1 as I4.
        let nx = h
            .fields
            .iter()
            .find(|f| f.name == "normal_z")
            .expect("normal_z");
        assert_eq!((nx.type_char, nx.size), ('F', 8));
        let label = h.fields.iter().find(|f| f.name == "label").expect("label");
        assert_eq!(label.type_char, 'I');
    }
}

#[test]
fn rgb_packed_as_u_and_as_f_and_rgba_alpha_decode_alike() {
    // Colour (r, g, b) = (200, 100, 7) → 0x00C86407; as U and float-packed F; alpha 255 / 128.
    let bits: u32 = 0x00C8_6407;
    let mk = |field: &str, ty: char, word: u32| {
        let mut b = format!(
            "VERSION .7\nFIELDS x y z {field}\nSIZE 4 4 4 4\nTYPE F F F {ty}\nCOUNT 1 1 1 1\nWIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA binary\n"
        )
        .into_bytes();
        for v in [1.0f32, 2.0, 3.0] {
            b.extend_from_slice(&v.to_le_bytes());
        }
        b.extend_from_slice(&word.to_le_bytes());
        b
    };
    let want = [200.0 / 255.0, 100.0 / 255.0, 7.0 / 255.0];
    for (field, ty, word) in [
        ("rgb", 'U', bits),
        ("rgb", 'F', bits),
        ("rgb", 'F', bits | 0xFF00_0000),
        ("rgba", 'U', bits | 0xFF00_0000),
    ] {
        let c = parse("c.pcd", &mk(field, ty, word), &keep()).expect("colour");
        assert_eq!(c.colors, Some(vec![want]), "{field} {ty} {word:#x}");
        assert!(c.fields.is_empty(), "opaque / rgb: no alpha field");
    }
    let c = parse("a.pcd", &mk("rgba", 'U', bits | 0x8000_0000), &keep()).expect("rgba");
    assert_eq!(
        c.field("alpha").map(|f| f.values.clone()),
        Some(vec![128.0])
    );
    for enc in ENCODINGS {
        let back = parse("a.pcd", &encode(&c, enc, [1.0, 0.0, 0.0, 0.0]), &keep()).expect("back");
        assert_same_cloud(&c, &back, &format!("rgba alpha via {enc:?}"));
    }
    // PCL writes float-packed rgb in ascii as the decimal of its 32 bits.
    let text = format!(
        "FIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F F\nWIDTH 1\nPOINTS 1\nDATA ascii\n1 2 3 {}\n",
        bits | 0xFF00_0000
    );
    let c = parse("t.pcd", text.as_bytes(), &keep()).expect("ascii rgb");
    assert_eq!(c.colors, Some(vec![want]));
}

#[test]
fn lenient_header_count_n_fields_and_nan_rows_in_ascii() {
    let text = "# a comment\r\nFIELDS x y z hist\r\nSIZE 4 4 4 2\r\nTYPE f f f u\r\nCOUNT 1 1 1 3\r\n\
                WIDTH   2\r\nHEIGHT 1\r\nunknown_key 7\r\nPOINTS 2\r\nDATA ascii\r\n\
                1.5 2 3 1 2 3\r\n\r\nnan nan nan 4 5 6\r\n";
    let c = parse("lenient.pcd", text.as_bytes(), &keep()).expect("lenient header");
    assert_eq!(c.len(), 2);
    let names: Vec<&str> = c.fields.iter().map(|f| f.name.as_str()).collect();
    assert_eq!(names, ["hist_0", "hist_1", "hist_2"]);
    assert_eq!(c.fields[2].values, vec![3.0, 6.0]);
    assert_eq!(c.fields[0].kind, ScalarKind::U16);
    // Unorganised + NaN: Auto and Error fail naming the row; Drop keeps row 0 with its index.
    for nan in [NanPolicy::Auto, NanPolicy::Error] {
        let e = parse(
            "lenient.pcd",
            text.as_bytes(),
            &ReadOptions {
                nan,
                ..Default::default()
            },
        )
        .expect_err("NaN");
        assert!(matches!(e, Error::NonFinite { index: 1, .. }), "{e}");
        assert!(e.to_string().starts_with("lenient.pcd: point 1"), "{e}");
    }
    let d = parse(
        "lenient.pcd",
        text.as_bytes(),
        &ReadOptions {
            nan: NanPolicy::Drop,
            ..Default::default()
        },
    )
    .expect("drop");
    assert_eq!(d.positions, vec![[1.5, 2.0, 3.0]]);
    assert_eq!(d.source_index, Some(vec![0]));
    assert_eq!(d.fields[1].values, vec![2.0]);
}

fn binary_cloud_bytes(n: usize, enc: PcdEncoding) -> Vec<u8> {
    let cloud = PointCloud {
        positions: (0..n).map(|i| [i as f64, (i % 7) as f64, 0.25]).collect(),
        colors: Some(vec![[0.2, 0.4, 0.6]; n]),
        ..Default::default()
    };
    encode(&cloud, enc, [1.0, 0.0, 0.0, 0.0])
}

fn expect_err(name: &str, bytes: &[u8], check: impl Fn(&Error) -> bool) {
    let t = Instant::now();
    let e = parse(name, bytes, &ReadOptions::default()).expect_err(name);
    assert!(check(&e), "{name}: unexpected error {e:?}");
    assert!(
        e.to_string().starts_with(name),
        "{name}: message must name the file: {e}"
    );
    assert!(t.elapsed().as_millis() < 200, "{name}: must fail fast");
}

#[test]
fn malformed_truncated_lying_and_empty_files_give_typed_errors_naming_the_file() {
    let bin = binary_cloud_bytes(100, PcdEncoding::Binary);
    expect_err(
        "trunc_bin.pcd",
        &bin[..bin.len() - 5],
        |e| matches!(e, Error::Truncated { detail, .. } if detail.contains("point 99 is the first incomplete")),
    );
    let comp = binary_cloud_bytes(100, PcdEncoding::BinaryCompressed);
    expect_err("trunc_comp.pcd", &comp[..comp.len() - 3], |e| {
        matches!(e, Error::Truncated { .. })
    });
    let data_at = comp
        .windows(23)
        .position(|w| w == b"DATA binary_compressed\n")
        .unwrap()
        + 23;
    expect_err("trunc_prefix.pcd", &comp[..data_at + 5], |e| {
        matches!(e, Error::Truncated { .. })
    });
    // Corrupt LZF: the first chunk becomes a back-reference before the start of the output.
    let mut bad = comp.clone();
    bad[data_at + 8] = 0xE0;
    bad[data_at + 9] = 0xFF;
    expect_err("corrupt.pcd", &bad, |e| {
        matches!(e, Error::Malformed { .. })
    });
    // Lying headers.
    assert!(bin.windows(11).any(|w| w == b"POINTS 100\n"));
    let lie = |from: &str, to: &str, src: &[u8]| -> Vec<u8> {
        let head_end = src.windows(5).position(|w| w == b"DATA ").unwrap();
        let mut h = String::from_utf8_lossy(&src[..head_end])
            .replace(from, to)
            .into_bytes();
        h.extend_from_slice(&src[head_end..]);
        h
    };
    expect_err(
        "points_vs_width.pcd",
        &lie("POINTS 100", "POINTS 99", &bin),
        |e| matches!(e, Error::Malformed { detail, .. } if detail.contains("POINTS 99") && detail.contains("100")),
    );
    let fewer = lie(
        "WIDTH 100\n",
        "WIDTH 90\n",
        &lie("POINTS 100", "POINTS 90", &bin),
    );
    expect_err(
        "understated.pcd",
        &fewer,
        |e| matches!(e, Error::Malformed { detail, .. } if detail.contains("10 more records")),
    );
    let huge = lie(
        "WIDTH 100\n",
        "WIDTH 2000000000\n",
        &lie("POINTS 100", "POINTS 2000000000", &bin),
    );
    expect_err("huge_bin.pcd", &huge, |e| {
        matches!(e, Error::Truncated { .. })
    });
    let huge_c = lie(
        "WIDTH 100\n",
        "WIDTH 2000000000\n",
        &lie("POINTS 100", "POINTS 2000000000", &comp),
    );
    expect_err("huge_comp.pcd", &huge_c, |e| {
        matches!(e, Error::Malformed { .. })
    });
    let huge_a = b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 2000000000\nPOINTS 2000000000\nDATA ascii\n1 2 3\n";
    expect_err("huge_ascii.pcd", huge_a, |e| {
        matches!(e, Error::Truncated { .. })
    });
    // Wrong row counts and row widths in ascii.
    let head = "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 3\nPOINTS 3\nDATA ascii\n";
    expect_err(
        "few_rows.pcd",
        format!("{head}1.0 2.0 3.0\n4.0 5.0 6.0\n").as_bytes(),
        |e| matches!(e, Error::Truncated { detail, .. } if detail.contains("2 of the 3")),
    );
    expect_err(
        "many_rows.pcd",
        format!("{head}1.0 2.0 3.0\n4.0 5.0 6.0\n7.0 8.0 9.0\n1.0 1.0 1.0\n").as_bytes(),
        |e| matches!(e, Error::Malformed { .. }),
    );
    expect_err(
        "short_row.pcd",
        format!("{head}1.0 2.0 3.0\n4.0 5.0\n7.0 8.0 9.0\n").as_bytes(),
        |e| matches!(e, Error::Malformed { detail, .. } if detail.contains("line 8")),
    );
    expect_err(
        "bad_number.pcd",
        format!("{head}1.0 2.0 3.0\n4.0 x 6.0\n7.0 8.0 9.0\n").as_bytes(),
        |e| matches!(e, Error::Malformed { .. }),
    );
    // NaN coordinates in an unorganised cloud, an empty cloud, and structural problems.
    expect_err(
        "nan.pcd",
        format!("{head}1.0 2.0 3.0\nnan 5.0 6.0\n7.0 8.0 9.0\n").as_bytes(),
        |e| matches!(e, Error::NonFinite { index: 1, .. }),
    );
    expect_err(
        "empty.pcd",
        b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 0\nPOINTS 0\nDATA binary\n",
        |e| matches!(e, Error::Empty { .. }),
    );
    expect_err(
        "all_nan.pcd",
        b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 1\nHEIGHT 2\nDATA ascii\nnan 0 0\n0 nan 0\n",
        |e| matches!(e, Error::Empty { .. }),
    );
    expect_err(
        "no_data.pcd",
        b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 1\n",
        |e| matches!(e, Error::Malformed { .. }),
    );
    expect_err(
        "sizes.pcd",
        b"FIELDS x y z\nSIZE 4 4\nTYPE F F F\nWIDTH 1\nDATA ascii\n1 2 3\n",
        |e| matches!(e, Error::Malformed { .. }),
    );
    expect_err(
        "no_xyz.pcd",
        b"FIELDS fpfh\nSIZE 4\nTYPE F\nCOUNT 33\nWIDTH 1\nDATA binary\n",
        |e| matches!(e, Error::Unsupported { .. }),
    );
    expect_err(
        "i64.pcd",
        b"FIELDS x y z t\nSIZE 4 4 4 8\nTYPE F F F I\nWIDTH 1\nDATA binary\n",
        |e| matches!(e, Error::Unsupported { .. }),
    );
    expect_err(
        "garbage.pcd",
        &[0xFFu8, 0xFE, 0x00, 0x10, b'\n', 0x80],
        |e| matches!(e, Error::Malformed { .. }),
    );
}

#[test]
fn writer_rejects_clouds_it_cannot_store() {
    let mut c = PointCloud::from_positions(vec![[0.0; 3]; 2]);
    c.fields.push(ScalarField {
        name: "x".into(),
        kind: ScalarKind::F32,
        values: vec![0.0; 2],
    });
    let mut out = Vec::new();
    let e = pcd::write_cloud(Path::new("clash.pcd"), &mut out, &c, PcdEncoding::Binary)
        .expect_err("clash");
    assert!(
        matches!(e, Error::InvalidInput(ref m) if m.contains("clash.pcd")),
        "{e}"
    );
    c.fields[0] = ScalarField {
        name: "level".into(),
        kind: ScalarKind::U8,
        values: vec![1.0, 300.0],
    };
    let e = pcd::write_cloud(Path::new("range.pcd"), &mut out, &c, PcdEncoding::Ascii)
        .expect_err("range");
    assert!(
        matches!(e, Error::InvalidInput(ref m) if m.contains("300")),
        "{e}"
    );
    c.fields[0].values = vec![1.0];
    let e =
        pcd::write_cloud(Path::new("len.pcd"), &mut out, &c, PcdEncoding::Ascii).expect_err("len");
    assert!(matches!(e, Error::InvalidInput(_)), "{e}");
}

#[test]
fn lzf_follows_liblzf_format_and_round_trips() {
    // Hand-built liblzf streams: literal "abc" then a 3-byte back-reference 3 back; and an
    // overlapping reference (distance 1, length 9 via the extended-length byte).
    assert_eq!(
        lzf::decompress(&[2, b'a', b'b', b'c', 0x20, 0x02], 6).unwrap(),
        b"abcabc"
    );
    assert_eq!(
        lzf::decompress(&[0, b'a', 0xE0, 0x00, 0x00], 10).unwrap(),
        b"aaaaaaaaaa"
    );
    assert!(
        lzf::decompress(&[0x20, 0x00], 3).is_err(),
        "reference before the start"
    );
    assert!(
        lzf::decompress(&[5, b'a'], 6).is_err(),
        "literal past the input"
    );
    assert!(
        lzf::decompress(&[2, b'a', b'b', b'c'], 4).is_err(),
        "short output"
    );
    let mut rng = 12345u64;
    let mut noise = || {
        rng = rng
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (rng >> 33) as u8
    };
    let random: Vec<u8> = (0..100_000).map(|_| noise()).collect();
    let runs: Vec<u8> = (0..200_000).map(|i| ((i / 1000) % 3) as u8).collect();
    let mixed: Vec<u8> = (0..300_000u32)
        .flat_map(|i| ((i % 640) as f32 * 0.001).to_le_bytes())
        .collect();
    for data in [vec![], vec![7], vec![1, 2], random, runs.clone(), mixed] {
        let c = lzf::compress(&data);
        assert_eq!(lzf::decompress(&c, data.len()).unwrap(), data);
    }
    assert!(
        lzf::compress(&runs).len() < runs.len() / 50,
        "runs compress"
    );
}

#[test]
fn million_point_binary_and_compressed_reads_are_fast() {
    let n = 1_000_000;
    let cloud = PointCloud {
        positions: (0..n)
            .map(|i| {
                let (u, v) = ((i % 1000) as f64, (i / 1000) as f64);
                [u * 0.001, v * 0.001, 1.0 + ((u * 0.05).sin() * 0.1)]
            })
            .collect(),
        colors: Some(
            (0..n)
                .map(|i| [(i % 256) as f64 / 255.0, 0.5, 0.25])
                .collect(),
        ),
        normals: Some(vec![[0.0, 0.0, 1.0]; n]),
        ..Default::default()
    };
    for enc in [PcdEncoding::Binary, PcdEncoding::BinaryCompressed] {
        let bytes = encode(&cloud, enc, [1.0, 0.0, 0.0, 0.0]);
        let mut best = f64::INFINITY;
        let mut back = PointCloud::default();
        for _ in 0..3 {
            let t = Instant::now();
            back = parse("big.pcd", &bytes, &ReadOptions::default()).expect("read");
            best = best.min(t.elapsed().as_secs_f64());
        }
        assert_eq!(back.len(), n);
        assert_eq!(
            back.positions[n - 1],
            cloud.positions[n - 1].map(|v| f64::from(v as f32))
        );
        eprintln!(
            "PCD read, 1M points x y z rgb normal_x/y/z ({enc:?}, {:.1} MB): {:.1} ms",
            bytes.len() as f64 / 1e6,
            best * 1e3
        );
        assert!(best < 1.0, "{enc:?} read took {best} s");
    }
}

#[test]
fn dispatch_reads_real_pcds_and_writes_each_pcd_encoding_atomically() {
    let Some(shared) = common::shared_dir("dispatch_reads_real_pcds") else {
        return;
    };
    let dir = tempfile::tempdir().expect("tempdir");
    let t = shared.join("data/real");
    for rel in [
        "pcl/test/office1.pcd",
        "Open3D/examples/test_data/fragment.pcd",
        "pcl-data/tutorials/template_alignment/object_template_0.pcd",
    ] {
        let src = t.join(rel);
        let direct = read(&src, &keep()).expect("direct");
        let via = pomona::io::read_cloud_with(&src, &keep()).unwrap_or_else(|e| panic!("{e}"));
        assert_same_cloud(&direct, &via, &format!("{rel}: dispatch vs direct"));
        for enc in ENCODINGS {
            let out = dir.path().join(format!("out_{enc:?}.pcd"));
            let opts = pomona::io::WriteOptions {
                pcd: enc,
                ..Default::default()
            };
            pomona::io::write_cloud_with(&out, &via, &opts).unwrap_or_else(|e| panic!("{e}"));
            let back = pomona::io::read_cloud_with(&out, &keep()).expect("read back");
            assert_same_cloud(&via, &back, &format!("{rel} via dispatch {enc:?}"));
        }
    }
}

#[test]
fn compressed_padding_block_may_be_present_or_absent() {
    // FIELDS x y z _ : PCL's column-major blocks, with and without the 4-byte padding block.
    let xs = [1.0f32, 2.0];
    let ys = [3.0f32, 4.0];
    let zs = [5.0f32, 6.0];
    let head =
        "FIELDS x y z _\nSIZE 4 4 4 4\nTYPE F F F F\nWIDTH 2\nPOINTS 2\nDATA binary_compressed\n";
    for with_padding in [true, false] {
        let mut raw = Vec::new();
        for col in [&xs, &ys, &zs] {
            for v in col.iter() {
                raw.extend_from_slice(&v.to_le_bytes());
            }
        }
        if with_padding {
            raw.extend_from_slice(&[0xAB; 8]);
        }
        let packed = lzf::compress(&raw);
        let mut file = head.as_bytes().to_vec();
        file.extend_from_slice(&(packed.len() as u32).to_le_bytes());
        file.extend_from_slice(&(raw.len() as u32).to_le_bytes());
        file.extend_from_slice(&packed);
        let c = parse("pad.pcd", &file, &keep()).expect("padding layout");
        assert_eq!(
            c.positions,
            vec![[1.0, 3.0, 5.0], [2.0, 4.0, 6.0]],
            "padding {with_padding}"
        );
        assert!(c.fields.is_empty());
    }
}
