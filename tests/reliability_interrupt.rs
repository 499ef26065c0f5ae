//! No lost data (issue 9, item 5): a run killed while it writes its output leaves the previous
//! output byte-for-byte intact and never a truncated file under the output's name.
//!
//! The test converts a multi-million-point binary PLY to ASCII XYZ (slow enough to catch in the
//! middle of writing), waits until the temporary sibling of the output is being filled, kills the
//! process with SIGKILL and checks the old output. SIGKILL cannot be caught, so the temporary file
//! may stay behind; the data under the real name is what must survive.

use pomona::PointCloud;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

/// The temporary siblings of `out` that `pomona::atomic` writes (`.NAME.PID.tmp`).
fn temp_siblings(dir: &Path, out_name: &str) -> Vec<std::path::PathBuf> {
    let prefix = format!(".{out_name}.");
    std::fs::read_dir(dir)
        .map(|rd| {
            rd.filter_map(|e| e.ok())
                .map(|e| e.path())
                .filter(|p| {
                    p.file_name()
                        .and_then(|n| n.to_str())
                        .is_some_and(|n| n.starts_with(&prefix) && n.ends_with(".tmp"))
                })
                .collect()
        })
        .unwrap_or_default()
}

#[test]
fn killing_convert_mid_write_keeps_the_previous_output() {
    let dir = tempfile::tempdir().unwrap();
    let n = 3_000_000usize;
    let cloud = PointCloud::from_positions(
        (0..n)
            .map(|i| {
                let t = i as f64 * 1e-6;
                [t.sin(), t.cos(), 1.0 + t]
            })
            .collect(),
    );
    let input = dir.path().join("big.ply");
    pomona::io::write_cloud(&input, &cloud).unwrap();
    let out = dir.path().join("out.xyz");
    let previous = b"0.5 0.5 0.5\n1 2 3\n".to_vec();
    std::fs::write(&out, &previous).unwrap();

    let mut child = Command::new(env!("CARGO_BIN_EXE_pomona"))
        .args(["convert", "big.ply", "out.xyz"])
        .current_dir(dir.path())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("start pomona convert");

    // Wait until the temporary output exists and has data in it, then kill.
    let start = Instant::now();
    let mut caught = false;
    while start.elapsed() < Duration::from_secs(60) {
        if let Ok(Some(_)) = child.try_wait() {
            break;
        }
        if temp_siblings(dir.path(), "out.xyz")
            .iter()
            .any(|p| std::fs::metadata(p).is_ok_and(|m| m.len() > 0))
        {
            child.kill().expect("kill pomona");
            caught = true;
            break;
        }
        std::thread::sleep(Duration::from_micros(200));
    }
    let status = child.wait().expect("wait for pomona");
    assert!(
        caught,
        "convert finished ({status}) before it could be interrupted; make the input larger"
    );
    assert!(!status.success(), "a killed run must not report success");
    let now = std::fs::read(&out).unwrap();
    assert_eq!(
        now, previous,
        "the previous output must survive an interrupted write byte for byte"
    );

    // The same command left to finish replaces the output with the full conversion.
    let done = Command::new(env!("CARGO_BIN_EXE_pomona"))
        .args(["convert", "big.ply", "out.xyz"])
        .current_dir(dir.path())
        .output()
        .expect("run pomona convert");
    assert!(
        done.status.success(),
        "{}",
        String::from_utf8_lossy(&done.stderr)
    );
    let text = std::fs::read_to_string(&out).unwrap();
    let rows = text
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .count();
    assert_eq!(rows, n, "the completed output holds every point");
}
