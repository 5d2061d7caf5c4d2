//! The 13 conformance geometries of `tests/data/measurement.json` (copied from
//! ../shared/conformance): resistance matrices and currents to 1e-9 relative.

use crate::common;

use common::{Geometry, evaluate, repo};
use elocate::model::{Corner, Electrode, ObjectConductivity};
use serde_json::Value;

fn number(v: &Value) -> f64 {
    match v {
        Value::String(s) if s == "inf" => f64::INFINITY,
        other => other.as_f64().expect("number"),
    }
}

fn relative_error(a: f64, b: f64, scale: f64) -> f64 {
    (a - b).abs() / scale
}

#[test]
fn all_conformance_cases_match_to_1e_9_relative() {
    let text =
        std::fs::read_to_string(repo("tests/data/measurement.json")).expect("conformance file");
    let data: Value = serde_json::from_str(&text).expect("json");
    let cases = data["cases"].as_array().expect("cases");
    assert_eq!(cases.len(), 13);
    for case in cases {
        let name = case["name"].as_str().unwrap();
        let electrodes: Vec<Electrode> = case["electrodes"]
            .as_array()
            .unwrap()
            .iter()
            .map(|e| Electrode::new(number(&e["x"]), number(&e["y"]), number(&e["radius"])))
            .collect();
        let sphere = case.get("sphere").map(|s| {
            (
                number(&s["d"]),
                number(&s["theta"]),
                number(&s["a"]),
                ObjectConductivity::from_value(number(&s["conductivity"])),
            )
        });
        let corner = case.get("walls").map(|w| Corner {
            dx: number(&w["dx"]),
            dy: number(&w["dy"]),
            theta_c: number(&w["theta_c"]),
        });
        let geometry = Geometry {
            sphere,
            corner,
            order: case["multipole_order"].as_u64().unwrap() as usize,
            medium: number(&case["medium_conductivity"]),
            voltage: number(&case["voltage"]),
        };
        let (r, i) = evaluate(&electrodes, &geometry);
        let expected_r: Vec<f64> = case["resistance"]
            .as_array()
            .unwrap()
            .iter()
            .flat_map(|row| row.as_array().unwrap().iter().map(number))
            .collect();
        let expected_i: Vec<f64> = case["currents"]
            .as_array()
            .unwrap()
            .iter()
            .map(number)
            .collect();
        assert_eq!(r.len(), expected_r.len(), "{name}");
        for (k, (a, b)) in r.iter().zip(&expected_r).enumerate() {
            assert!(
                relative_error(*a, *b, b.abs()) < 1e-9,
                "{name}: R[{k}] = {a}, expected {b}"
            );
        }
        for (k, (a, b)) in i.iter().zip(&expected_i).enumerate() {
            assert!(
                relative_error(*a, *b, b.abs()) < 1e-9,
                "{name}: I[{k}] = {a}, expected {b}"
            );
        }
    }
}

#[test]
fn basal_currents_of_the_default_probe_are_the_spec_reference() {
    let i = common::default_currents(None, None, 8);
    for (a, b) in i.iter().zip([7.4221e-3, 6.1069e-3, 6.0229e-3]) {
        assert!((a - b).abs() < 0.00006e-3, "{a} vs {b}");
    }
}
