//! The malformed-input corpus (issue 9, item 2) run through every subcommand that reads a cloud.
//!
//! Each case is a file we write ourselves: truncated binaries, headers that lie about counts,
//! unknown types, NaN and Inf coordinates, all-identical points, a zero-colour cloud, a one-point
//! cloud, a cloud without colours, garbage, and 2-billion-point declared sizes. For every
//! subcommand and every case the binary must either succeed (the input is legal) or exit non-zero
//! with a message on stderr that names the file — and never panic, never hang, and never leave a
//! half-written output under the output's name.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// One corpus file: its name, its bytes and whether a reader must accept it.
struct Case {
    name: &'static str,
    bytes: Vec<u8>,
    legal: bool,
}

fn ply_header(format: &str, n: u64, props: &str) -> String {
    format!("ply\nformat {format} 1.0\nelement vertex {n}\n{props}end_header\n")
}

const XYZRGB: &str = "property float x\nproperty float y\nproperty float z\n\
                      property uchar red\nproperty uchar green\nproperty uchar blue\n";

/// A small coloured scene: a red ball in front of a green plane, `n` points in all.
fn scene_rows(n: usize) -> Vec<([f32; 3], [u8; 3])> {
    (0..n)
        .map(|i| {
            let t = i as f32 / n as f32;
            if i % 3 == 0 {
                let (a, b) = (t * 40.0, t * 97.0);
                let r = 0.04;
                (
                    [
                        r * a.sin() * b.cos(),
                        r * a.sin() * b.sin(),
                        1.0 + r * a.cos(),
                    ],
                    [200, 30, 30],
                )
            } else {
                let (u, v) = ((i % 61) as f32 / 61.0, (i / 61) as f32 / (n as f32 / 61.0));
                ([u * 0.4 - 0.2, v * 0.4 - 0.2, 1.1], [40, 160, 50])
            }
        })
        .collect()
}

fn binary_ply(rows: &[([f32; 3], [u8; 3])], declared: u64) -> Vec<u8> {
    let mut b = ply_header("binary_little_endian", declared, XYZRGB).into_bytes();
    for (p, c) in rows {
        for v in p {
            b.extend_from_slice(&v.to_le_bytes());
        }
        b.extend_from_slice(c);
    }
    b
}

fn ascii_ply(rows: &[(String, [u8; 3])]) -> Vec<u8> {
    let mut s = ply_header("ascii", rows.len() as u64, XYZRGB);
    for (p, c) in rows {
        s.push_str(&format!("{p} {} {} {}\n", c[0], c[1], c[2]));
    }
    s.into_bytes()
}

fn corpus() -> Vec<Case> {
    let scene = scene_rows(2000);
    let full = binary_ply(&scene, scene.len() as u64);
    let mut cases = vec![
        Case {
            name: "valid.ply",
            bytes: full.clone(),
            legal: true,
        },
        Case {
            name: "truncated.ply",
            bytes: full[..full.len() * 2 / 3].to_vec(),
            legal: false,
        },
        Case {
            name: "count_too_large.ply",
            bytes: binary_ply(&scene[..100], 5000),
            legal: false,
        },
        Case {
            name: "count_too_small.ply",
            bytes: binary_ply(&scene, 100),
            legal: false,
        },
        Case {
            name: "unknown_type.ply",
            bytes: format!(
                "{}1 2 3\n",
                ply_header(
                    "ascii",
                    1,
                    "property quux x\nproperty float y\nproperty float z\n"
                )
            )
            .into_bytes(),
            legal: false,
        },
        Case {
            name: "nan.ply",
            bytes: ascii_ply(&[
                ("0 0 1".into(), [1, 2, 3]),
                ("nan 0 1".into(), [1, 2, 3]),
                ("1 1 1".into(), [1, 2, 3]),
            ]),
            legal: false,
        },
        Case {
            name: "inf.pcd",
            bytes: b"# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n\
                     WIDTH 3\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 3\nDATA ascii\n\
                     0 0 1\ninf 0 1\n1 1 1\n"
                .to_vec(),
            legal: false,
        },
        Case {
            name: "identical.ply",
            bytes: binary_ply(&vec![([0.1, 0.2, 1.0], [200, 30, 30]); 500], 500),
            legal: true,
        },
        Case {
            name: "zero_colour.ply",
            bytes: binary_ply(
                &scene
                    .iter()
                    .map(|(p, _)| (*p, [0, 0, 0]))
                    .collect::<Vec<_>>(),
                scene.len() as u64,
            ),
            legal: true,
        },
        Case {
            name: "one_point.ply",
            bytes: ascii_ply(&[("0 0 1".into(), [200, 30, 30])]),
            legal: true,
        },
        Case {
            name: "no_colour.xyz",
            bytes: scene
                .iter()
                .map(|(p, _)| format!("{} {} {}\n", p[0], p[1], p[2]))
                .collect::<String>()
                .into_bytes(),
            legal: true,
        },
        Case {
            name: "empty.ply",
            bytes: ply_header("ascii", 0, XYZRGB).into_bytes(),
            legal: false,
        },
        Case {
            name: "huge_declared.ply",
            bytes: binary_ply(&scene[..10], 2_000_000_000),
            legal: false,
        },
        Case {
            name: "huge_declared.pcd",
            bytes: b"# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n\
                     WIDTH 2000000000\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2000000000\n\
                     DATA binary\n\0\0\0\0\0\0\0\0\0\0\0\0"
                .to_vec(),
            legal: false,
        },
    ];
    let mut garbage = Vec::with_capacity(4096);
    let mut x: u64 = 0x9e37_79b9_7f4a_7c15;
    for _ in 0..4096 {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        garbage.push((x >> 24) as u8);
    }
    cases.push(Case {
        name: "garbage.xyz",
        bytes: garbage,
        legal: false,
    });
    cases
}

/// A subcommand invocation: `IN` is replaced by the input path, `DIR` by a folder holding only it.
struct Sub {
    args: &'static [&'static str],
    /// The output the command writes (relative to the run's directory), if any.
    output: Option<&'static str>,
}

const SUBCOMMANDS: &[Sub] = &[
    Sub {
        args: &["info", "IN"],
        output: None,
    },
    Sub {
        args: &["convert", "IN", "out.pcd"],
        output: Some("out.pcd"),
    },
    Sub {
        args: &["preprocess", "IN", "-o", "pre.ply"],
        output: Some("pre.ply"),
    },
    Sub {
        args: &["segment", "IN", "-o", "seg.ply"],
        output: Some("seg.ply"),
    },
    Sub {
        args: &[
            "features",
            "IN",
            "--descriptor",
            "color-fpfh",
            "-o",
            "feats.csv",
        ],
        output: Some("feats.csv"),
    },
    Sub {
        args: &["predict", "IN", "-o", "pred.ply", "--json", "pred.json"],
        output: Some("pred.ply"),
    },
    Sub {
        args: &["fruits", "IN", "-o", "fruits.json"],
        output: Some("fruits.json"),
    },
    Sub {
        args: &["train", "DIR", "-o", "model.json", "--classifier", "svm"],
        output: Some("model.json"),
    },
    Sub {
        args: &[
            "report", "--model", "MODEL", "--test", "DIR", "-o", "report",
        ],
        output: None,
    },
];

struct Outcome {
    success: bool,
    code: Option<i32>,
    stderr: String,
    elapsed: Duration,
}

fn run(args: &[String], cwd: &Path, limit: Duration) -> Outcome {
    let start = Instant::now();
    let mut child = Command::new(env!("CARGO_BIN_EXE_pomona"))
        .args(args)
        .current_dir(cwd)
        .env("RAYON_NUM_THREADS", "2")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start pomona");
    let stderr = child.stderr.take().expect("stderr piped");
    let reader = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = std::io::Read::read_to_string(&mut std::io::BufReader::new(stderr), &mut s);
        s
    });
    let status = loop {
        if let Some(s) = child.try_wait().expect("poll pomona") {
            break s;
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            panic!("pomona {args:?} did not finish in {limit:?} (a hang)");
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    Outcome {
        success: status.success(),
        code: status.code(),
        stderr: reader.join().unwrap_or_default(),
        elapsed: start.elapsed(),
    }
}

#[test]
fn every_subcommand_on_every_malformed_case_succeeds_or_names_the_file() {
    let root = tempfile::tempdir().unwrap();
    let mut failures = Vec::new();
    let mut ran = 0;
    for case in corpus() {
        for (k, sub) in SUBCOMMANDS.iter().enumerate() {
            let cwd: PathBuf = root.path().join(format!("{}-{k}", case.name));
            let data = cwd.join("data");
            std::fs::create_dir_all(&data).unwrap();
            let input = data.join(case.name);
            std::fs::write(&input, &case.bytes).unwrap();
            let args: Vec<String> = sub
                .args
                .iter()
                .map(|a| match *a {
                    "IN" => input.to_string_lossy().into_owned(),
                    "DIR" => data.to_string_lossy().into_owned(),
                    "MODEL" => concat!(env!("CARGO_MANIFEST_DIR"), "/models/default.json").into(),
                    other => other.to_string(),
                })
                .collect();
            // A previous output that a failed run must leave untouched.
            let sentinel = b"previous output\n";
            if let Some(out) = sub.output {
                std::fs::write(cwd.join(out), sentinel).unwrap();
            }
            let o = run(&args, &cwd, Duration::from_secs(120));
            ran += 1;
            let what = format!("pomona {} on {}", sub.args[0], case.name);
            if o.stderr.contains("panicked") || o.code == Some(101) {
                failures.push(format!("{what}: panicked: {}", o.stderr.trim()));
                continue;
            }
            if o.success {
                // `info` and `convert` read losslessly: they keep NaN/Inf rows (a conversion
                // never drops data), so those files are legal for them.
                let lossless = matches!(sub.args[0], "info" | "convert")
                    && matches!(case.name, "nan.ply" | "inf.pcd");
                if !case.legal && !lossless && !matches!(sub.args[0], "train" | "report") {
                    failures.push(format!("{what}: accepted an illegal input"));
                }
            } else {
                // The message names the input file (or, for train, its folder's file).
                let names_folder =
                    matches!(sub.args[0], "train" | "report") && o.stderr.contains("data");
                if !o.stderr.contains(case.name) && !names_folder {
                    failures.push(format!(
                        "{what}: error does not name the file: {}",
                        o.stderr.trim()
                    ));
                }
                if o.stderr.trim().is_empty() {
                    failures.push(format!("{what}: failed without a message"));
                }
                if let Some(out) = sub.output {
                    let now = std::fs::read(cwd.join(out)).unwrap_or_default();
                    if now != sentinel {
                        failures.push(format!("{what}: failed but replaced the previous output"));
                    }
                }
            }
            eprintln!(
                "{what}: {} in {:.2} s",
                if o.success { "ok" } else { "error" },
                o.elapsed.as_secs_f64()
            );
        }
    }
    assert!(ran > 0);
    assert!(
        failures.is_empty(),
        "{} of {ran} runs misbehaved:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

/// A turntable folder whose images are truncated, empty, not images at all, or of mixed sizes:
/// `reconstruct silhouettes` and `reconstruct rgbd` exit non-zero naming the bad file, never panic.
#[test]
fn reconstruct_on_broken_image_folders_names_the_file() {
    fn png(w: u32, h: u32) -> Vec<u8> {
        let mut buf = Vec::new();
        let img =
            image::RgbImage::from_fn(w, h, |x, y| image::Rgb([(x * 7) as u8, (y * 5) as u8, 90]));
        img.write_to(&mut std::io::Cursor::new(&mut buf), image::ImageFormat::Png)
            .unwrap();
        buf
    }
    let good = png(32, 24);
    type Folder = Vec<(String, Vec<u8>)>;
    let cases: Vec<(&str, Folder)> = vec![
        (
            "truncated",
            vec![
                ("image_0.png".into(), good.clone()),
                ("image_1.png".into(), good[..good.len() / 2].to_vec()),
            ],
        ),
        (
            "empty",
            vec![
                ("image_0.png".into(), good.clone()),
                ("image_1.png".into(), Vec::new()),
            ],
        ),
        (
            "not_an_image",
            vec![
                ("image_0.png".into(), good.clone()),
                ("image_1.png".into(), b"hello, not a png".to_vec()),
            ],
        ),
        (
            "mixed_sizes",
            vec![
                ("image_0.png".into(), good.clone()),
                ("image_1.png".into(), png(16, 16)),
            ],
        ),
    ];
    let root = tempfile::tempdir().unwrap();
    let mut failures = Vec::new();
    for (name, files) in cases {
        let dir = root.path().join(name);
        std::fs::create_dir_all(&dir).unwrap();
        for (f, bytes) in &files {
            std::fs::write(dir.join(f), bytes).unwrap();
        }
        for mode in ["silhouettes", "rgbd"] {
            let args = vec![
                "reconstruct".to_string(),
                mode.to_string(),
                dir.to_string_lossy().into_owned(),
                "-o".to_string(),
                root.path()
                    .join(format!("{name}-{mode}.ply"))
                    .to_string_lossy()
                    .into_owned(),
            ];
            let o = run(&args, root.path(), Duration::from_secs(60));
            let what = format!("reconstruct {mode} on {name}");
            if o.stderr.contains("panicked") || o.code == Some(101) {
                failures.push(format!("{what}: panicked: {}", o.stderr.trim()));
            } else if o.success {
                failures.push(format!("{what}: accepted a broken folder"));
            } else if !o.stderr.contains(name) {
                failures.push(format!(
                    "{what}: error does not name the folder or file: {}",
                    o.stderr.trim()
                ));
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
