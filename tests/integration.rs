//! The integration tests, one binary: each file of `tests/` beside this one is a module here,
//! so that the suite links the library and its dependencies once instead of two dozen times
//! (each test binary weighed about 200 MB, and a clean `cargo test` filled 5.5 GB of `target/`;
//! now 2.6 GB).
//! `allocations.rs` stays a binary of its own, because its counting allocator would count every
//! other test's allocations too. A new file of `tests/` runs only once it is named below
//! (`autotests = false` in `Cargo.toml`).

mod common;

mod bank;
mod bem;
mod calibrate;
mod cli_run;
mod cli_validation;
mod conformance;
mod contrast;
mod filterpy_reference;
mod missing;
mod model_properties;
mod plots;
mod reconstruction;
mod recording;
mod refine;
mod regression;
mod robustness;
mod scenes;
mod simulate;
mod smoother;
mod streaming;
mod sweep;
mod ukf;

/// With `autotests = false` a file of `tests/` that no `mod` line names would never run: every
/// one of them is named above, but `allocations.rs`, a target of its own in `Cargo.toml`.
#[test]
fn every_file_of_tests_is_a_module_here() {
    let tests = common::repo("tests");
    let this = std::fs::read_to_string(tests.join("integration.rs")).unwrap();
    let mut left_out = Vec::new();
    for entry in std::fs::read_dir(&tests).unwrap() {
        let name = entry.unwrap().file_name().into_string().unwrap();
        let Some(stem) = name.strip_suffix(".rs") else {
            continue;
        };
        if stem != "integration"
            && stem != "allocations"
            && !this.contains(&format!("\nmod {stem};\n"))
        {
            left_out.push(name);
        }
    }
    assert!(
        left_out.is_empty(),
        "not modules of tests/integration.rs: {left_out:?}"
    );
}
