//! The text a scenario is read from, with `--set KEY=VALUE` overrides appended after the file's
//! own text so that every span, the file's or an override's, maps back to where the user wrote it.

use crate::error::{InputError, Location};
use std::ops::Range;
use std::path::{Path, PathBuf};
use toml::Spanned;
use toml::de::{DeArray, DeString, DeTable, DeValue};

/// One `--set` override: its dotted key path and where its value sits in the combined text.
#[derive(Debug, Clone)]
struct Override {
    argument: String,
    key: String,
    value: Range<usize>,
    line: Range<usize>,
}

/// A scenario file's text plus its overrides, and the map from byte offsets to locations.
#[derive(Debug, Clone)]
pub struct ScenarioSource {
    path: PathBuf,
    text: String,
    file_len: usize,
    overrides: Vec<Override>,
}

impl ScenarioSource {
    /// The file's text and the overrides `KEY=VALUE` (as given to `--set`).
    pub fn new(path: &Path, file_text: String, overrides: &[String]) -> Result<Self, InputError> {
        let file_len = file_text.len();
        let mut text = file_text;
        let mut parsed = Vec::with_capacity(overrides.len());
        for argument in overrides {
            let shown = format!("--set {argument}");
            let Some((key, value)) = argument.split_once('=') else {
                return Err(InputError::at(
                    Location::Argument(shown),
                    "expected KEY=VALUE",
                ));
            };
            let key = key.trim();
            if key.is_empty() || key.split('.').any(str::is_empty) {
                return Err(InputError::at(
                    Location::Argument(shown),
                    "expected a dotted key such as `filter.alpha`",
                ));
            }
            text.push('\n');
            let line_start = text.len();
            text.push_str("--set ");
            text.push_str(key);
            text.push('=');
            let value_start = text.len();
            text.push_str(value.trim());
            let value_end = text.len();
            parsed.push(Override {
                argument: shown,
                key: key.to_string(),
                value: value_start..value_end,
                line: line_start..value_end,
            });
        }
        Ok(Self {
            path: path.to_path_buf(),
            text,
            file_len,
            overrides: parsed,
        })
    }

    /// The scenario file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The location of a span's start: the file's line and column, or the override it came from.
    pub fn locate(&self, span: Option<Range<usize>>) -> Location {
        let Some(span) = span else {
            return Location::WholeFile(self.path.clone());
        };
        if span.start <= self.file_len {
            return Location::in_text(&self.path, &self.text[..self.file_len], span.start);
        }
        self.overrides
            .iter()
            .find(|o| o.line.start <= span.start && span.start <= o.line.end)
            .map_or(Location::WholeFile(self.path.clone()), |o| {
                Location::Argument(o.argument.clone())
            })
    }

    /// An [`InputError`] at `span`.
    pub fn error(&self, span: Range<usize>, message: impl Into<String>) -> InputError {
        InputError::at(self.locate(Some(span)), message)
    }

    /// Parses the file and applies the overrides, giving the spanned document.
    pub fn document(&self) -> Result<Spanned<DeTable<'_>>, InputError> {
        let mut root = DeTable::parse(&self.text[..self.file_len])
            .map_err(|e| InputError::at(self.locate(e.span()), toml_message(&e)))?;
        for o in &self.overrides {
            let raw = &self.text[o.value.clone()];
            let value = match DeValue::parse(raw) {
                Ok(v) => shift(v, o.value.start),
                // A bare word (`scene=cube`, `data=run.csv`) is taken as a string.
                Err(_) => Spanned::new(o.value.clone(), DeValue::String(DeString::Borrowed(raw))),
            };
            insert(root.get_mut(), &o.key, o.line.clone(), value).map_err(|message| {
                InputError::at(Location::Argument(o.argument.clone()), message)
            })?;
        }
        Ok(root)
    }
}

/// The message of a toml error without its rendered snippet.
pub fn toml_message(error: &toml::de::Error) -> String {
    error.message().trim().to_string()
}

/// Moves every span of a value parsed on its own by `offset` bytes.
fn shift(value: Spanned<DeValue<'_>>, offset: usize) -> Spanned<DeValue<'_>> {
    let span = value.span();
    let span = span.start + offset..span.end + offset;
    let inner = match value.into_inner() {
        DeValue::Array(items) => {
            let mut shifted = DeArray::new();
            for item in items.iter().cloned() {
                shifted.push(shift(item, offset));
            }
            DeValue::Array(shifted)
        }
        DeValue::Table(mut table) => {
            for (_, item) in table.iter_mut() {
                let taken = std::mem::replace(item, Spanned::new(0..0, DeValue::Boolean(false)));
                *item = shift(taken, offset);
            }
            DeValue::Table(table)
        }
        other => other,
    };
    Spanned::new(span, inner)
}

/// Sets the dotted `key` (numeric parts index arrays) in `table` to `value`, creating tables
/// as needed; `span` is the override's own, given to any key it creates.
fn insert<'i>(
    table: &mut DeTable<'i>,
    key: &'i str,
    span: Range<usize>,
    value: Spanned<DeValue<'i>>,
) -> Result<(), String> {
    let parts: Vec<&'i str> = key.split('.').collect();
    insert_in_table(table, &parts, &span, value, key)
}

fn insert_in_table<'i>(
    table: &mut DeTable<'i>,
    parts: &[&'i str],
    span: &Range<usize>,
    value: Spanned<DeValue<'i>>,
    key: &str,
) -> Result<(), String> {
    let Some((first, rest)) = parts.split_first() else {
        return Err("empty key".into());
    };
    let name = Spanned::new(span.clone(), DeString::Borrowed(*first));
    if rest.is_empty() {
        table.insert(name, value);
        return Ok(());
    }
    let child = table
        .entry(name)
        .or_insert_with(|| Spanned::new(span.clone(), DeValue::Table(DeTable::new())));
    insert_in_value(child.get_mut(), rest, span, value, key)
}

fn insert_in_value<'i>(
    target: &mut DeValue<'i>,
    parts: &[&'i str],
    span: &Range<usize>,
    value: Spanned<DeValue<'i>>,
    key: &str,
) -> Result<(), String> {
    match target {
        DeValue::Table(table) => insert_in_table(table, parts, span, value, key),
        DeValue::Array(items) => {
            let Some((first, rest)) = parts.split_first() else {
                return Err("empty key".into());
            };
            let len = items.len();
            let slot = first
                .parse::<usize>()
                .ok()
                .and_then(|i| items.get_mut(i))
                .ok_or_else(|| {
                    format!("`{key}`: `{first}` is not an index of an array of {len}")
                })?;
            if rest.is_empty() {
                *slot = value;
                Ok(())
            } else {
                insert_in_value(slot.get_mut(), rest, span, value, key)
            }
        }
        _ => Err(format!("`{key}`: `{}` is not a table", parts[0])),
    }
}
