//! The Rerun recording, read back through a memory sink: entity paths, one row per input row for
//! every time series on timeline `time`, and values equal to the run's records.

use crate::common;

use common::repo;
use elocate::output::recording::{log_run, write_recording};
use elocate::pipeline::load_experiment;
use elocate::run::{RunOptions, RunOutput, run};
use elocate::scenario::Scenario;
use rerun::log::{Chunk, LogMsg};
use std::collections::BTreeMap;

fn corner_run() -> RunOutput {
    let scenario = Scenario::load(&repo("scenarios/corner.toml"), &[]).unwrap();
    let experiment = load_experiment(&scenario, None).unwrap();
    run(&scenario, &experiment, RunOptions::default()).unwrap()
}

/// Temporal chunks of the recording store, by entity path.
fn recorded(output: &RunOutput) -> (BTreeMap<String, Vec<Chunk>>, Vec<String>) {
    let (rec, storage) = rerun::RecordingStreamBuilder::new("elocate")
        .memory()
        .unwrap();
    log_run(&rec, output).unwrap();
    rec.flush_blocking().unwrap();
    let mut temporal: BTreeMap<String, Vec<Chunk>> = BTreeMap::new();
    let mut statics = Vec::new();
    for message in storage.take() {
        if let LogMsg::ArrowMsg(_, arrow) = message {
            let chunk = Chunk::from_arrow_msg(&arrow).unwrap();
            let path = chunk.entity_path().to_string();
            if chunk.is_static() {
                statics.push(path);
            } else {
                temporal.entry(path).or_default().push(chunk);
            }
        }
    }
    (temporal, statics)
}

fn scalars(chunks: &[Chunk]) -> Vec<f64> {
    let component = rerun::Scalars::descriptor_scalars().component;
    chunks
        .iter()
        .flat_map(|c| {
            c.iter_slices::<f64>(component)
                .flat_map(|s| s.to_vec())
                .collect::<Vec<_>>()
        })
        .collect()
}

fn rows(chunks: &[Chunk]) -> usize {
    chunks.iter().map(|c| c.num_rows()).sum()
}

#[test]
fn every_series_has_one_value_per_row_on_the_time_timeline() {
    let output = corner_run();
    let n = output.filter().records.len();
    let (temporal, statics) = recorded(&output);
    for state in ["dx", "dy", "theta_c", "d", "theta", "a"] {
        for part in ["estimate", "upper", "lower", "truth"] {
            let path = format!("/state/{state}/{part}");
            let chunks = temporal
                .get(&path)
                .unwrap_or_else(|| panic!("{path} missing"));
            assert_eq!(rows(chunks), n, "{path}");
            assert!(
                chunks
                    .iter()
                    .all(|c| c.timelines().keys().any(|t| t.as_str() == "time"))
            );
        }
    }
    for k in 1..=3 {
        for part in ["measured", "predicted"] {
            assert_eq!(rows(&temporal[&format!("/currents/i{k}/{part}")]), n);
        }
    }
    assert_eq!(rows(&temporal["/nis/value"]), n);
    // Projection events: one point per row that projected; the χ² bounds are two-point lines.
    let events = output
        .filter()
        .records
        .iter()
        .filter(|r| r.projections > 0)
        .count();
    assert!(events > 0);
    assert_eq!(rows(&temporal["/filter/projections"]), events);
    assert_eq!(rows(&temporal["/nis/lower95"]), 2);
    assert_eq!(rows(&temporal["/nis/upper95"]), 2);
    for scene in [
        "/sensor/object/estimate",
        "/sensor/object/ellipse_2sigma",
        "/sensor/object/truth",
        "/sensor/walls/estimate",
        "/sensor/walls/truth",
        "/world/sensor",
        "/world/object/estimate",
    ] {
        assert!(temporal.contains_key(scene), "{scene}");
    }
    for fixed in [
        "/sensor/body",
        "/sensor/electrodes",
        "/world/walls",
        "/world/path/estimate",
    ] {
        assert!(statics.iter().any(|s| s == fixed), "{fixed}");
    }
}

#[test]
fn recorded_values_are_the_run_records() {
    let output = corner_run();
    let (temporal, _) = recorded(&output);
    let d = scalars(&temporal["/state/d/estimate"]);
    let upper = scalars(&temporal["/state/d/upper"]);
    let predicted = scalars(&temporal["/currents/i2/predicted"]);
    let nis = scalars(&temporal["/nis/value"]);
    let truth = scalars(&temporal["/state/theta_c/truth"]);
    for k in [0, 1000, output.filter().records.len() - 1] {
        let r = &output.filter().records[k];
        assert_eq!(d[k], r.state[3]);
        assert_eq!(upper[k], r.state[3] + r.sd[3]);
        assert_eq!(predicted[k], r.predicted[1]);
        assert_eq!(nis[k], r.nis.unwrap());
        assert_eq!(truth[k], r.truth.unwrap()[2]);
    }
}

#[test]
fn the_recording_file_is_written() {
    let output = corner_run();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("recording.rrd");
    write_recording(&output, &path).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    assert!(bytes.len() > 100_000, "{} bytes", bytes.len());
    assert_eq!(&bytes[..4], b"RRF2", "rrd magic");
}

#[test]
fn the_recording_says_where_it_came_from() {
    let (rec, storage) = rerun::RecordingStreamBuilder::new("elocate")
        .memory()
        .unwrap();
    elocate::output::recording::log_provenance(&rec, "# Provenance\n\n- elocate 0.1.0").unwrap();
    rec.flush_blocking().unwrap();
    let statics: Vec<String> = storage
        .take()
        .into_iter()
        .filter_map(|message| match message {
            LogMsg::ArrowMsg(_, arrow) => {
                let chunk = Chunk::from_arrow_msg(&arrow).unwrap();
                chunk.is_static().then(|| chunk.entity_path().to_string())
            }
            _ => None,
        })
        .collect();
    assert!(statics.iter().any(|p| p == "/provenance"), "{statics:?}");
}
