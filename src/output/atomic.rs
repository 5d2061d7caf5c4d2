//! Staged output files: each is written to a hidden temporary beside its target and renamed over
//! it only on [`StagedFiles::commit`], so a run that fails leaves earlier outputs untouched.

use crate::error::Error;
use std::path::{Path, PathBuf};

/// Files written to temporaries, waiting to be renamed into place.
#[derive(Debug, Default)]
pub struct StagedFiles {
    staged: Vec<(PathBuf, PathBuf)>,
}

fn write_error(path: &Path) -> impl FnOnce(std::io::Error) -> Error + '_ {
    move |source| Error::Write {
        path: path.to_path_buf(),
        source,
    }
}

impl StagedFiles {
    /// No files yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// The temporary path that will become `target`.
    pub fn temporary_for(&mut self, target: &Path) -> Result<PathBuf, Error> {
        let folder = target
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        std::fs::create_dir_all(folder).map_err(write_error(folder))?;
        let name = target
            .file_name()
            .map_or_else(|| "output".into(), |n| n.to_string_lossy().into_owned());
        let temporary = folder.join(format!(".{name}.{}.tmp", std::process::id()));
        self.staged.push((temporary.clone(), target.to_path_buf()));
        Ok(temporary)
    }

    /// Stages `bytes` for `target`.
    pub fn write(&mut self, target: &Path, bytes: &[u8]) -> Result<(), Error> {
        let temporary = self.temporary_for(target)?;
        std::fs::write(&temporary, bytes).map_err(write_error(target))
    }

    /// Renames every staged file into place.
    pub fn commit(mut self) -> Result<(), Error> {
        for (temporary, target) in std::mem::take(&mut self.staged) {
            std::fs::rename(&temporary, &target).map_err(write_error(&target))?;
        }
        Ok(())
    }
}

impl Drop for StagedFiles {
    /// Removes the temporaries of an abandoned (failed) write.
    fn drop(&mut self) {
        for (temporary, _) in &self.staged {
            let _ = std::fs::remove_file(temporary);
        }
    }
}
