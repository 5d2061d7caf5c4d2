//! Peak memory against the record's length (issue 11), as whole processes: `elocate run` on
//! simulated sphere records of growing length (1 kHz, the probe circling the sphere), without
//! the recording, with it, and with `--smooth`, each under `/usr/bin/time -f %M` (the peak
//! resident set size of the process). A streamed run stays flat; `--smooth` holds the record
//! and the backward pass's per-row steps (about 370 bytes a row for the sphere's 3 states).
//!
//! `cargo bench --bench memory` runs 10⁴, 10⁵ and 10⁶ rows; `ELOCATE_MEMORY_ROWS=2000000` (a
//! comma-separated list) sets others.

use std::path::Path;
use std::process::Command;

/// The sphere scenario at 1 kHz for `rows` rows, circling at 2 cm/s on a 20 cm radius.
fn scenario(dir: &Path, rows: usize) -> std::path::PathBuf {
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/sphere.toml"),
    )
    .expect("the bundled sphere scenario");
    let duration = (rows - 1) as f64 * 1e-3;
    let text: String = text
        .lines()
        .map(|line| {
            if line.starts_with("data =") {
                "data = \"record.csv\"".to_string()
            } else if line.starts_with("dt =") {
                "dt = 0.001".to_string()
            } else if line.starts_with("segments =") {
                format!("segments = [ {{ duration = {duration}, v = 0.02, omega = 0.1 }} ]")
            } else {
                line.to_string()
            }
        })
        .map(|line| line + "\n")
        .collect();
    let path = dir.join("record.toml");
    std::fs::write(&path, text).expect("a scenario in the temporary folder");
    path
}

/// Peak resident set size (MB) and wall time (s) of `elocate ARGS`.
fn measure(args: &[&str]) -> (f64, f64) {
    let output = Command::new("/usr/bin/time")
        .args(["-f", "%M %e"])
        .arg(env!("CARGO_BIN_EXE_elocate"))
        .args(args)
        .output()
        .expect("/usr/bin/time runs");
    assert!(
        output.status.success(),
        "elocate {args:?} failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let stderr = String::from_utf8_lossy(&output.stderr);
    let last = stderr.lines().last().unwrap_or_default();
    let mut figures = last
        .split_whitespace()
        .map(|v| v.parse::<f64>().unwrap_or(f64::NAN));
    let kb = figures.next().unwrap_or(f64::NAN);
    let seconds = figures.next().unwrap_or(f64::NAN);
    (kb / 1024.0, seconds)
}

fn main() {
    if std::env::args().any(|a| a == "--list") {
        return;
    }
    let sizes: Vec<usize> = std::env::var("ELOCATE_MEMORY_ROWS")
        .ok()
        .map(|v| v.split(',').filter_map(|s| s.trim().parse().ok()).collect())
        .unwrap_or_else(|| vec![10_000, 100_000, 1_000_000]);
    println!("peak memory of `elocate run` (whole process, /usr/bin/time %M) against rows");
    println!(
        "{:>10}  {:>14}  {:>14}  {:>14}",
        "rows", "streamed MB", "+recording MB", "--smooth MB"
    );
    for rows in sizes {
        let dir = tempfile::tempdir().expect("a temporary folder");
        let toml = scenario(dir.path(), rows);
        let csv = dir.path().join("record.csv");
        let status = Command::new(env!("CARGO_BIN_EXE_elocate"))
            .arg("simulate")
            .arg(&toml)
            .arg("--out")
            .arg(&csv)
            .output()
            .expect("elocate simulate runs");
        assert!(status.status.success(), "simulate failed");
        let out = |name: &str| dir.path().join(name).display().to_string();
        let toml = toml.display().to_string();
        let streamed = measure(&["run", &toml, "--no-recording", "--out", &out("a")]);
        let recorded = measure(&["run", &toml, "--out", &out("b")]);
        let smoothed = measure(&[
            "run",
            &toml,
            "--no-recording",
            "--smooth",
            "--out",
            &out("c"),
        ]);
        println!(
            "{rows:>10}  {:>8.1} ({:>4.1} s)  {:>8.1} ({:>4.1} s)  {:>8.1} ({:>4.1} s)",
            streamed.0, streamed.1, recorded.0, recorded.1, smoothed.0, smoothed.1
        );
    }
}
