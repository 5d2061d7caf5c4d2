//! The SVG figures of `--plots`: written by the CLI, and holding the expected series.

use crate::common;

use assert_cmd::Command;
use common::repo;

#[test]
fn plots_are_written_with_every_series() {
    let dir = tempfile::tempdir().unwrap();
    Command::cargo_bin("elocate")
        .unwrap()
        .arg("run")
        .arg(repo("scenarios/corner.toml"))
        .arg("--out")
        .arg(dir.path())
        .args(["--plots", "--no-recording"])
        .assert()
        .success();
    let read = |name: &str| {
        std::fs::read_to_string(dir.path().join(name)).unwrap_or_else(|_| panic!("{name} missing"))
    };
    let states = read("states.svg");
    assert!(states.starts_with("<svg"));
    for state in ["dx", "dy", "theta_c", "d", "theta", "a"] {
        assert!(
            states.contains(&format!(">\n{state}\n</text>")),
            "panel {state}"
        );
    }
    // Per panel one line and one legend mark each: estimate (blue), truth (red), ±σ (light blue).
    let lines = |svg: &str, color: &str| {
        svg.matches(&format!(
            "<polyline fill=\"none\" opacity=\"1\" stroke=\"#{color}\""
        ))
        .count()
    };
    assert_eq!(
        (
            lines(&states, "1F77B4"),
            lines(&states, "D62728"),
            lines(&states, "9ECAE1")
        ),
        (12, 12, 24)
    );
    let walls = read("walls.svg");
    assert_eq!(
        (
            lines(&walls, "1F77B4"),
            lines(&walls, "D62728"),
            lines(&walls, "9ECAE1")
        ),
        (6, 6, 12)
    );
    let currents = read("currents.svg");
    for k in 1..=3 {
        assert!(currents.contains(&format!(">\ni{k}\n</text>")));
    }
    assert_eq!(
        (lines(&currents, "1F77B4"), lines(&currents, "6E6E6E")),
        (6, 6),
        "measured and predicted per receiver"
    );
    let scene = read("scene.svg");
    for t in ["t = 0.00 s", "t = 5.00 s", "t = 25.00 s"] {
        assert!(scene.contains(t), "{t}");
    }
    assert!(!dir.path().join("recording.rrd").exists());
}
