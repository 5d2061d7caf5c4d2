//! Robustness of the readers: arbitrary bytes, and mutations of real inputs (the first 50 lines
//! of fixtures/sphere.csv, scenarios/corner.toml: bytes and lines deleted, duplicated, replaced
//! or swapped, awkward tokens inserted), fed to the input-CSV reader and to the scenario parser.
//! Neither may panic, and every error names where it is: the CSV's file, line and column (or the
//! file alone for an empty one), the scenario's file (with line and column where one applies),
//! and is bad input (exit code 2).
//! 64 cases per property keep the file to a few seconds in a debug build; set ROBUSTNESS_CASES
//! for a longer hunt.

use crate::common;

use common::repo;
use elocate::experiment::parse_experiment;
use elocate::scenario::Scenario;
use proptest::prelude::*;
use proptest::sample::Index;
use std::path::Path;

const CSV_NAME: &str = "data.csv";
const TOML_NAME: &str = "corner.toml";

/// Tokens that readers trip over.
const TOKENS: &[&str] = &[
    ",",
    "\"",
    "\n",
    "\r\n",
    "\r",
    "=",
    "[",
    "]",
    "{",
    "}",
    ".",
    "-",
    "+",
    "e",
    "#",
    "'",
    "\\",
    "\u{feff}",
    "\u{fffd}",
    "é",
    "\0",
    "nan",
    "NaN",
    "inf",
    "-inf",
    "1e309",
    "1e-400",
    "-0",
    "0x10",
    "18446744073709551616",
    "99999999999",
    "true",
    "\"\"\"",
    "[[a]]",
    "[filter]",
    "theta",
    "t",
    "i1",
    "true_d",
    " ",
    "\t",
];

/// One edit of an input.
#[derive(Debug, Clone)]
enum Mutation {
    DeleteByte(Index),
    DuplicateByte(Index),
    ReplaceByte(Index, u8),
    InsertToken(Index, Index),
    DeleteLine(Index),
    DuplicateLine(Index),
    SwapLines(Index, Index),
    ReplaceLine(Index, Vec<u8>),
    Truncate(Index),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        any::<Index>().prop_map(Mutation::DeleteByte),
        any::<Index>().prop_map(Mutation::DuplicateByte),
        (any::<Index>(), any::<u8>()).prop_map(|(i, b)| Mutation::ReplaceByte(i, b)),
        (any::<Index>(), any::<Index>()).prop_map(|(i, t)| Mutation::InsertToken(i, t)),
        any::<Index>().prop_map(Mutation::DeleteLine),
        any::<Index>().prop_map(Mutation::DuplicateLine),
        (any::<Index>(), any::<Index>()).prop_map(|(i, j)| Mutation::SwapLines(i, j)),
        (
            any::<Index>(),
            proptest::collection::vec(any::<u8>(), 0..40)
        )
            .prop_map(|(i, b)| Mutation::ReplaceLine(i, b)),
        any::<Index>().prop_map(Mutation::Truncate),
    ]
}

fn lines(bytes: &[u8]) -> Vec<Vec<u8>> {
    bytes
        .split_inclusive(|b| *b == b'\n')
        .map(<[u8]>::to_vec)
        .collect()
}

fn apply(mut bytes: Vec<u8>, mutations: &[Mutation]) -> Vec<u8> {
    for m in mutations {
        match m {
            Mutation::DeleteByte(i) if !bytes.is_empty() => {
                bytes.remove(i.index(bytes.len()));
            }
            Mutation::DuplicateByte(i) if !bytes.is_empty() => {
                let k = i.index(bytes.len());
                bytes.insert(k, bytes[k]);
            }
            Mutation::ReplaceByte(i, b) if !bytes.is_empty() => {
                let k = i.index(bytes.len());
                bytes[k] = *b;
            }
            Mutation::InsertToken(i, t) => {
                let k = i.index(bytes.len() + 1);
                let token = TOKENS[t.index(TOKENS.len())].as_bytes();
                bytes.splice(k..k, token.iter().copied());
            }
            Mutation::Truncate(i) => {
                let k = i.index(bytes.len() + 1);
                bytes.truncate(k);
            }
            Mutation::DeleteLine(i)
            | Mutation::DuplicateLine(i)
            | Mutation::SwapLines(i, _)
            | Mutation::ReplaceLine(i, _) => {
                let mut all = lines(&bytes);
                if all.is_empty() {
                    continue;
                }
                let k = i.index(all.len());
                match m {
                    Mutation::DeleteLine(_) => {
                        all.remove(k);
                    }
                    Mutation::DuplicateLine(_) => {
                        let line = all[k].clone();
                        all.insert(k, line);
                    }
                    Mutation::SwapLines(_, j) => {
                        let j = j.index(all.len());
                        all.swap(k, j);
                    }
                    Mutation::ReplaceLine(_, b) => {
                        let mut line = b.clone();
                        line.push(b'\n');
                        all[k] = line;
                    }
                    _ => unreachable!(),
                }
                bytes = all.concat();
            }
            _ => {}
        }
    }
    bytes
}

fn sphere_csv_head() -> Vec<u8> {
    let text = std::fs::read(repo("fixtures/sphere.csv")).unwrap();
    lines(&text)
        .into_iter()
        .take(50)
        .collect::<Vec<_>>()
        .concat()
}

fn corner_toml() -> Vec<u8> {
    std::fs::read(repo("scenarios/corner.toml")).unwrap()
}

/// Whether `message` starts with `name:LINE:COLUMN: `.
fn has_file_line_column(message: &str, name: &str) -> bool {
    let Some(rest) = message.strip_prefix(name).and_then(|r| r.strip_prefix(':')) else {
        return false;
    };
    let mut parts = rest.splitn(3, ':');
    let number =
        |p: Option<&str>| p.is_some_and(|p| !p.is_empty() && p.bytes().all(|b| b.is_ascii_digit()));
    number(parts.next()) && number(parts.next()) && parts.next().is_some_and(|m| m.starts_with(' '))
}

/// Reads `bytes` as the input CSV `data.csv` of the default probe and a sphere scene: never a
/// panic; an error names the file and, unless the file is empty, the line and column.
fn check_csv(bytes: &[u8]) -> Result<(), TestCaseError> {
    let result = parse_experiment(Path::new(CSV_NAME), bytes, 3, &["d", "theta", "a"]);
    match result {
        Ok(experiment) => {
            prop_assert!(experiment.rows() > 0);
            prop_assert!(experiment.t.windows(2).all(|w| w[0] < w[1]));
        }
        Err(e) => {
            let message = e.to_string();
            prop_assert_eq!(elocate::Error::from(e).exit_code(), 2);
            prop_assert!(
                has_file_line_column(&message, CSV_NAME)
                    || message.starts_with("data.csv: empty file"),
                "no location in {message:?}"
            );
        }
    }
    Ok(())
}

/// Parses `bytes` (as text, invalid UTF-8 replaced, as reading a file with it would have
/// failed earlier) as the scenario `corner.toml`: never a panic; an error names the file.
fn check_toml(bytes: &[u8]) -> Result<(), TestCaseError> {
    let text = String::from_utf8_lossy(bytes).into_owned();
    if let Err(e) = Scenario::parse(Path::new(TOML_NAME), text, &[]) {
        let message = e.to_string();
        prop_assert_eq!(elocate::Error::from(e).exit_code(), 2);
        prop_assert!(
            has_file_line_column(&message, TOML_NAME)
                || message.starts_with(&format!("{TOML_NAME}: ")),
            "no location in {message:?}"
        );
    }
    Ok(())
}

/// Cases per property: 64, or `ROBUSTNESS_CASES` for a longer hunt.
fn cases() -> u32 {
    std::env::var("ROBUSTNESS_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(64)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(cases()))]

    #[test]
    fn arbitrary_bytes_as_a_csv(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        check_csv(&bytes)?;
    }

    #[test]
    fn arbitrary_csv_like_text(cells in proptest::collection::vec(
        prop_oneof![
            Just(",".to_string()), Just("\n".to_string()), Just("t".to_string()),
            Just("v".to_string()), Just("omega".to_string()), Just("i1".to_string()),
            Just("i2".to_string()), Just("i3".to_string()), Just("true_d".to_string()),
            Just("\"".to_string()), Just("".to_string()), Just("nan".to_string()),
            any::<f64>().prop_map(|v| v.to_string()), any::<u8>().prop_map(|v| v.to_string()),
        ],
        0..120,
    )) {
        check_csv(cells.concat().as_bytes())?;
    }

    #[test]
    fn mutated_fixture_csv(mutations in proptest::collection::vec(mutation(), 1..8)) {
        check_csv(&apply(sphere_csv_head(), &mutations))?;
    }

    #[test]
    fn arbitrary_bytes_as_a_scenario(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        check_toml(&bytes)?;
    }

    #[test]
    fn mutated_corner_scenario(mutations in proptest::collection::vec(mutation(), 1..8)) {
        check_toml(&apply(corner_toml(), &mutations))?;
    }
}

/// The unmutated inputs are valid, so the mutations start from inputs that pass.
#[test]
fn the_seeds_of_the_mutations_are_valid() {
    parse_experiment(
        Path::new(CSV_NAME),
        &sphere_csv_head(),
        3,
        &["d", "theta", "a"],
    )
    .unwrap();
    Scenario::parse(
        Path::new(TOML_NAME),
        String::from_utf8(corner_toml()).unwrap(),
        &[],
    )
    .unwrap();
}
