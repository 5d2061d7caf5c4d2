//! Staged output files: each is written to a hidden temporary with a unique name beside its
//! target (`.{name}.XXXXXX.tmp`, made with `O_EXCL` by the `tempfile` crate, so two stagings in
//! one process or in two never share one), and all of them are renamed into place together by
//! [`StagedFiles::commit`], so a run that fails leaves earlier outputs untouched.
//!
//! [`StagedFiles::commit`] first fsyncs the data of every staged file, then renames them in the
//! order they were staged, then fsyncs each destination folder (and the parent of a folder that
//! staging created). What a crash or a kill leaves behind:
//!
//! - **Before the renames** (while the run computes or writes): every earlier output is as it
//!   was. Some `.*.tmp` files may stay in the destination folder; nothing reads them and they
//!   may be deleted. (A run that fails with an error, rather than a crash, removes its own,
//!   and the folders it created for them.)
//! - **Between two renames**: every file is whole, either the earlier run's or the new one's,
//!   never a mix within one file, because each file's data is on disk before its rename and a
//!   rename replaces a file in one step. The run's files may however be partly new and partly
//!   old: those staged first are new. The run stages `summary.json` last, so a `summary.json`
//!   from the new run means every other file of that run is in place too. The files not yet
//!   renamed stay as `.*.tmp` files.
//! - **After [`StagedFiles::commit`] returned**: the new files are in place and durable.
//!
//! A staged file written as a stream (`estimates.csv`) is also synced as it grows, by a
//! [`BackgroundSync`], so that its last fsync has only the tail left; that changes nothing of the
//! above.
//!
//! A file that an earlier run wrote and this one does not (e.g. `smoothed.csv` from a run with
//! `--smooth`) is left as it was.

use crate::error::Error;
use std::path::{Path, PathBuf};
use tempfile::TempPath;

/// One file waiting to be renamed into place.
#[derive(Debug)]
struct Staged {
    /// The temporary, deleted when dropped unless persisted.
    temporary: TempPath,
    /// Where it goes.
    target: PathBuf,
    /// Whether its data is on disk before the commit (written by [`StagedFiles::write`], or
    /// by a writer that fsyncs it itself).
    synced: bool,
}

/// Files written to temporaries, waiting to be renamed into place.
#[derive(Debug, Default)]
pub struct StagedFiles {
    staged: Vec<Staged>,
    /// Folders to fsync after the renames: the targets' folders and the parents of folders
    /// that staging created.
    folders: Vec<PathBuf>,
    /// Folders that staging created, removed again (when empty) if nothing is committed.
    created: Vec<PathBuf>,
}

impl Drop for StagedFiles {
    /// A staging given up removes its temporaries, then the folders it created that are left
    /// empty, deepest first.
    fn drop(&mut self) {
        self.staged.clear();
        self.created
            .sort_by_key(|f| std::cmp::Reverse(f.components().count()));
        for folder in &self.created {
            let _ = std::fs::remove_dir(folder);
        }
    }
}

/// Syncs a file's data on a thread of its own whenever asked, so that a writer can have what it
/// has written so far made durable while it goes on writing (and its last fsync has only the
/// tail left). Requests made while one waits are merged into it.
#[derive(Debug)]
pub struct BackgroundSync {
    requests: Option<std::sync::mpsc::SyncSender<()>>,
    worker: Option<std::thread::JoinHandle<std::io::Result<()>>>,
}

impl BackgroundSync {
    /// Starts the thread, with a handle of its own on `file`.
    pub fn start(file: &std::fs::File) -> std::io::Result<Self> {
        let file = file.try_clone()?;
        let (requests, incoming) = std::sync::mpsc::sync_channel::<()>(1);
        let worker = std::thread::Builder::new()
            .name("fsync".into())
            .spawn(move || {
                for () in incoming {
                    file.sync_data()?;
                }
                Ok(())
            })?;
        Ok(Self {
            requests: Some(requests),
            worker: Some(worker),
        })
    }

    /// Asks for the data written so far (to the file, not to a buffer in front of it) to be
    /// synced, without waiting.
    pub fn request(&self) {
        if let Some(requests) = &self.requests {
            // Full: a sync is asked for already and will cover this. Gone: the thread stopped
            // on an error, which `finish` returns.
            let _ = requests.try_send(());
        }
    }

    /// Waits for the syncs asked for and returns the first error. (The file shares its error
    /// state with this thread's handle, so an error seen here may not be seen again by the
    /// writer's own fsync: it must come from here.)
    pub fn finish(mut self) -> std::io::Result<()> {
        self.requests = None;
        match self.worker.take().map(std::thread::JoinHandle::join) {
            Some(Ok(result)) => result,
            Some(Err(_)) => Err(std::io::Error::other("the fsync thread failed")),
            None => Ok(()),
        }
    }
}

fn write_error(path: &Path) -> impl FnOnce(std::io::Error) -> Error + '_ {
    move |source| Error::Write {
        path: path.to_path_buf(),
        source,
    }
}

/// The folder of `path`, `.` for a bare file name.
fn folder_of(path: &Path) -> &Path {
    path.parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."))
}

/// Flushes a folder's entries (the renames into it) to disk.
fn sync_folder(folder: &Path) -> std::io::Result<()> {
    #[cfg(unix)]
    {
        std::fs::File::open(folder)?.sync_all()
    }
    #[cfg(not(unix))]
    {
        let _ = folder;
        Ok(())
    }
}

impl StagedFiles {
    /// No files yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Creates the temporary of `target` (and its folder) under a name no other staging uses.
    fn create(&mut self, target: &Path) -> Result<tempfile::NamedTempFile, Error> {
        let folder = folder_of(target);
        // The folders to create, deepest first; each one's parent gains an entry to fsync.
        let created: Vec<PathBuf> = folder
            .ancestors()
            .take_while(|f| !f.as_os_str().is_empty() && !f.is_dir())
            .map(Path::to_path_buf)
            .collect();
        if !created.is_empty() {
            std::fs::create_dir_all(folder).map_err(write_error(folder))?;
            self.created.extend(created.iter().cloned());
        }
        for f in created.iter().map(|f| folder_of(f)).chain([folder]) {
            if !self.folders.iter().any(|known| known == f) {
                self.folders.push(f.to_path_buf());
            }
        }
        let name = target
            .file_name()
            .map_or_else(|| "output".into(), |n| n.to_string_lossy().into_owned());
        let prefix = format!(".{name}.");
        let mut builder = tempfile::Builder::new();
        builder.prefix(&prefix).suffix(".tmp");
        // The permissions of an ordinary new file (0666 less the umask), not tempfile's 0600.
        #[cfg(unix)]
        builder.permissions(std::os::unix::fs::PermissionsExt::from_mode(0o666));
        builder.tempfile_in(folder).map_err(write_error(target))
    }

    /// The temporary path that will become `target`, for a writer that opens it by name (such as
    /// the recording). The file exists, empty, until the writer replaces its contents.
    pub fn temporary_for(&mut self, target: &Path) -> Result<PathBuf, Error> {
        let temporary = self.create(target)?.into_temp_path();
        let path = temporary.to_path_buf();
        self.staged.push(Staged {
            temporary,
            target: target.to_path_buf(),
            synced: false,
        });
        Ok(path)
    }

    /// [`StagedFiles::temporary_for`] for a writer that fsyncs the file itself before the
    /// caller commits (as the formatting thread of `estimates.csv` does, beside the rest of the
    /// run's end): commit does not fsync it again. The caller must wait for that writer, and
    /// give up the commit if it failed.
    pub fn temporary_synced_by_writer(&mut self, target: &Path) -> Result<PathBuf, Error> {
        let path = self.temporary_for(target)?;
        if let Some(staged) = self.staged.last_mut() {
            staged.synced = true;
        }
        Ok(path)
    }

    /// Stages `bytes` for `target`; they are on disk when this returns.
    pub fn write(&mut self, target: &Path, bytes: &[u8]) -> Result<(), Error> {
        use std::io::Write;
        let mut file = self.create(target)?;
        file.write_all(bytes).map_err(write_error(target))?;
        file.as_file().sync_all().map_err(write_error(target))?;
        self.staged.push(Staged {
            temporary: file.into_temp_path(),
            target: target.to_path_buf(),
            synced: true,
        });
        Ok(())
    }

    /// Commits every staged file: fsyncs the data of those not yet synced, renames all of them
    /// into place in staging order, then fsyncs their folders. On an error the files not yet
    /// renamed are removed.
    pub fn commit(mut self) -> Result<(), Error> {
        let staged = std::mem::take(&mut self.staged);
        for file in staged.iter().filter(|f| !f.synced) {
            std::fs::OpenOptions::new()
                .write(true)
                .open(&file.temporary)
                .and_then(|f| f.sync_all())
                .map_err(write_error(&file.target))?;
        }
        for file in staged {
            let target = file.target;
            file.temporary
                .persist(&target)
                .map_err(|e| write_error(&target)(e.error))?;
        }
        // The folders now hold the run's files: they stay whatever happens next.
        self.created.clear();
        sync_folders(&self.folders)
    }
}

/// Fsyncs every folder, each but the first on a thread of its own, so that the file system can
/// commit them together (one journal commit instead of one after another); every fsync has
/// returned when this does, and the first failure in the folders' order is reported.
fn sync_folders(folders: &[PathBuf]) -> Result<(), Error> {
    let Some((first, rest)) = folders.split_first() else {
        return Ok(());
    };
    std::thread::scope(|scope| {
        let others: Vec<_> = rest
            .iter()
            .map(|folder| {
                let spawned = std::thread::Builder::new()
                    .name("fsync-folder".into())
                    .spawn_scoped(scope, move || sync_folder(folder));
                (folder, spawned)
            })
            .collect();
        let mut result = sync_folder(first).map_err(write_error(first));
        for (folder, spawned) in others {
            // A thread that could not start leaves its folder to this one.
            let synced = match spawned {
                Ok(handle) => handle
                    .join()
                    .unwrap_or_else(|_| Err(std::io::Error::other("the fsync thread failed"))),
                Err(_) => sync_folder(folder),
            };
            if result.is_ok() {
                result = synced.map_err(write_error(folder));
            }
        }
        result
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temporaries(folder: &Path) -> Vec<String> {
        std::fs::read_dir(folder)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.ends_with(".tmp"))
            .collect()
    }

    /// A file synced in the background while it is written keeps every byte, in order, and
    /// the syncs report no error.
    #[test]
    fn a_background_sync_keeps_the_file_whole() {
        use std::io::Write;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("grown.csv");
        let mut file = std::fs::File::create(&path).unwrap();
        let sync = BackgroundSync::start(&file).unwrap();
        let mut expected = Vec::new();
        for k in 0..2000 {
            let line = format!("{k},{}\n", k as f64 * 0.1);
            file.write_all(line.as_bytes()).unwrap();
            expected.extend_from_slice(line.as_bytes());
            if k % 100 == 0 {
                sync.request();
            }
        }
        sync.finish().unwrap();
        file.sync_all().unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), expected);
    }

    #[test]
    fn two_stagings_of_one_target_never_share_a_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("estimates.csv");
        let (mut a, mut b) = (StagedFiles::new(), StagedFiles::new());
        let names: Vec<PathBuf> = (0..4)
            .flat_map(|_| [a.temporary_for(&target), b.temporary_for(&target)])
            .map(Result::unwrap)
            .collect();
        for (i, name) in names.iter().enumerate() {
            assert!(!names[..i].contains(name), "{name:?} used twice");
            let file = name.file_name().unwrap().to_string_lossy();
            assert!(file.starts_with(".estimates.csv.") && file.ends_with(".tmp"));
        }
        a.write(&target, b"a").unwrap();
        b.write(&target, b"b").unwrap();
        drop(a);
        assert_eq!(temporaries(dir.path()).len(), 5, "b's stay until b ends");
        b.commit().unwrap();
        assert_eq!(std::fs::read(&target).unwrap(), b"b");
        assert!(temporaries(dir.path()).is_empty());
    }

    #[test]
    fn a_dropped_staging_removes_the_folders_it_created_and_no_other() {
        let dir = tempfile::tempdir().unwrap();
        let kept = dir.path().join("kept");
        std::fs::create_dir(&kept).unwrap();
        let mut staged = StagedFiles::new();
        staged
            .write(&dir.path().join("new/deeper/summary.json"), b"{}")
            .unwrap();
        staged.temporary_for(&kept.join("estimates.csv")).unwrap();
        assert!(dir.path().join("new/deeper").is_dir());
        drop(staged);
        assert!(!dir.path().join("new").exists(), "created, so removed");
        assert!(kept.is_dir(), "there before, so kept");
        assert_eq!(std::fs::read_dir(&kept).unwrap().count(), 0);
        // A committed staging keeps its folders.
        let mut staged = StagedFiles::new();
        let target = dir.path().join("new/summary.json");
        staged.write(&target, b"{}").unwrap();
        staged.commit().unwrap();
        assert_eq!(std::fs::read(&target).unwrap(), b"{}");
    }

    #[test]
    fn a_dropped_staging_leaves_earlier_outputs_untouched() {
        let dir = tempfile::tempdir().unwrap();
        let (first, second) = (dir.path().join("a.csv"), dir.path().join("b.json"));
        let mut earlier = StagedFiles::new();
        earlier.write(&first, b"old a").unwrap();
        earlier.write(&second, b"old b").unwrap();
        earlier.commit().unwrap();

        let mut failed = StagedFiles::new();
        failed.write(&first, b"new a").unwrap();
        let recording = failed.temporary_for(&second).unwrap();
        std::fs::write(&recording, b"half of new b").unwrap();
        drop(failed);
        assert_eq!(std::fs::read(&first).unwrap(), b"old a");
        assert_eq!(std::fs::read(&second).unwrap(), b"old b");
        assert!(temporaries(dir.path()).is_empty());

        let mut next = StagedFiles::new();
        next.write(&first, b"new a").unwrap();
        let recording = next.temporary_for(&second).unwrap();
        std::fs::write(&recording, b"new b").unwrap();
        assert_eq!(
            std::fs::read(&first).unwrap(),
            b"old a",
            "not before commit"
        );
        next.commit().unwrap();
        assert_eq!(std::fs::read(&first).unwrap(), b"new a");
        assert_eq!(std::fs::read(&second).unwrap(), b"new b");
    }

    #[test]
    fn folders_are_created_and_files_get_ordinary_permissions() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("new/deeper/summary.json");
        let mut staged = StagedFiles::new();
        staged.write(&target, b"{}").unwrap();
        staged.commit().unwrap();
        assert_eq!(std::fs::read(&target).unwrap(), b"{}");
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let plain = dir.path().join("plain");
            std::fs::write(&plain, b"").unwrap();
            let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
            assert_eq!(mode(&target), mode(&plain));
        }
    }
}
