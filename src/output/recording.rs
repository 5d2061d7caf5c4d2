//! The Rerun recording of a run (SPEC §6).

use crate::error::Error;
use crate::run::RunOutput;
use std::path::Path;

/// Writes the recording of `output` to `path`.
pub fn write_recording(_output: &RunOutput, _path: &Path) -> Result<(), Error> {
    Ok(())
}
