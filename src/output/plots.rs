//! SVG figures like the paper's Figs. 9–11, written with `--plots` (issue 4).

use crate::error::Error;
use crate::run::RunOutput;

/// The figures of a run as (file name, SVG text).
pub fn figures(_output: &RunOutput) -> Result<Vec<(String, String)>, Error> {
    Ok(Vec::new())
}
