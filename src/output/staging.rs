//! Output folders that hold either the previous complete result or the new one, never a mix.
//!
//! A command builds its files in a staging folder beside `--out` — `.NAME.drillsim-new` in the
//! same parent folder, hence on the same file system — and, once the result is complete, swaps it
//! in for `--out` in one step (`renameat2(RENAME_EXCHANGE)` on Linux; elsewhere, or on a file
//! system without it, two renames whose gap [`OutputDir::prepare`] repairs on the next start).
//! Until then the previous result in `--out` is untouched, whatever happens to the process: a
//! signal, `SIGKILL`, a full disk. The staging folder of an interrupted run is removed on the next
//! start (or, for `drillsim mc --resume`, continued).
//!
//! Because the folder is replaced as a whole, [`OutputDir::prepare`] refuses an existing `--out`
//! that holds anything drillsim did not write there (so `--out .` cannot replace a project).
//! It also checks, before any work, that the folder can be created and written.

use std::io::Write;
use std::path::{Path, PathBuf};

/// Entries drillsim writes into an output folder (any of which an existing `--out` may hold).
pub const KNOWN_ENTRIES: [&str; 14] = [
    "summary.json",
    "timeseries.csv",
    "profile.csv",
    "profile_envelope.csv",
    "buckling.json",
    "campbell.json",
    "stats.csv",
    "paths.csv",
    "partial.json",
    "map.csv",
    "report.html",
    "plots",
    "samples.csv",
    "uq-part.json",
];

/// Why an output folder cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum OutputDirError {
    /// `--out` names something that is not a folder.
    #[error("{} exists and is not a folder; name a new or existing output folder", .0.display())]
    NotAFolder(PathBuf),
    /// `--out` has no final name (`/`, `..`).
    #[error("{} does not name a folder that can be replaced; give e.g. `results/run1`", .0.display())]
    NoName(PathBuf),
    /// The folder (or its staging folder) cannot be created.
    #[error("cannot create {}: {err}", .path.display())]
    NotCreatable {
        /// What could not be created.
        path: PathBuf,
        /// The error.
        err: std::io::Error,
    },
    /// The folder cannot be written.
    #[error("cannot write in {}: {err}", .path.display())]
    NotWritable {
        /// Where.
        path: PathBuf,
        /// The error.
        err: std::io::Error,
    },
    /// An existing folder holds something drillsim did not write.
    #[error(
        "{} holds `{entry}`, which drillsim did not write; the folder is replaced as a whole when \
         the new result is complete, so give a new or empty folder, or a previous drillsim output \
         folder", .path.display()
    )]
    Foreign {
        /// The folder.
        path: PathBuf,
        /// The first foreign entry.
        entry: String,
    },
}

/// An output folder being replaced: the final `out` and its staging folder.
#[derive(Debug)]
pub struct OutputDir {
    out: PathBuf,
    staging: PathBuf,
}

fn sibling(out: &Path, suffix: &str) -> Option<PathBuf> {
    let name = out.file_name()?;
    let mut s = std::ffi::OsString::from(".");
    s.push(name);
    s.push(suffix);
    Some(out.with_file_name(s))
}

/// The staging folder of `out`: `.NAME.drillsim-new` beside it.
pub fn staging_path(out: &Path) -> Option<PathBuf> {
    sibling(out, ".drillsim-new")
}

fn old_path(out: &Path) -> Option<PathBuf> {
    sibling(out, ".drillsim-old")
}

/// Whether `name` is an entry drillsim writes (a `.partial` file of an older drillsim included).
fn is_known(name: &str) -> bool {
    KNOWN_ENTRIES.contains(&name) || name.ends_with(".partial")
}

impl OutputDir {
    /// Checks `out` before any work and creates its empty staging folder (or, with
    /// `keep_staging`, keeps one left by an interrupted run): `out` must be a folder or not
    /// exist, hold only drillsim's entries, and its parent must allow creating and writing the
    /// staging folder. A staging folder left by an interrupted run is removed first unless
    /// `keep_staging`.
    pub fn prepare(out: &Path, keep_staging: bool) -> Result<Self, OutputDirError> {
        let mut out = out.to_path_buf();
        if let Ok(meta) = std::fs::symlink_metadata(&out)
            && meta.file_type().is_symlink()
        {
            // Replace the folder the link points to, not the link.
            out = std::fs::canonicalize(&out).map_err(|err| OutputDirError::NotCreatable {
                path: out.clone(),
                err,
            })?;
        }
        let (Some(staging), Some(old)) = (staging_path(&out), old_path(&out)) else {
            return Err(OutputDirError::NoName(out));
        };
        if out.file_name().is_some_and(|n| n == "..") {
            return Err(OutputDirError::NoName(out));
        }
        // Repair the gap of a two-rename swap interrupted on a previous run.
        if old.is_dir() {
            if !out.exists() {
                let _ = std::fs::rename(&old, &out);
            } else {
                let _ = std::fs::remove_dir_all(&old);
            }
        }
        match std::fs::metadata(&out) {
            Ok(m) if !m.is_dir() => return Err(OutputDirError::NotAFolder(out)),
            Ok(_) => {
                let entries =
                    std::fs::read_dir(&out).map_err(|err| OutputDirError::NotWritable {
                        path: out.clone(),
                        err,
                    })?;
                for e in entries.flatten() {
                    let name = e.file_name().to_string_lossy().into_owned();
                    if !is_known(&name) {
                        return Err(OutputDirError::Foreign {
                            path: out,
                            entry: name,
                        });
                    }
                }
            }
            Err(_) => {}
        }
        let parent = match out.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        std::fs::create_dir_all(&parent).map_err(|err| OutputDirError::NotCreatable {
            path: out.clone(),
            err,
        })?;
        if staging.exists() && !keep_staging {
            std::fs::remove_dir_all(&staging).map_err(|err| OutputDirError::NotWritable {
                path: staging.clone(),
                err,
            })?;
        }
        if !staging.is_dir() {
            std::fs::create_dir(&staging).map_err(|err| OutputDirError::NotCreatable {
                path: out.clone(),
                err,
            })?;
        }
        // A folder can be created yet refuse writes (read-only mount, quota): find out now.
        let probe = staging.join(".write-test");
        let written = std::fs::File::create(&probe).and_then(|mut f| {
            f.write_all(b"drillsim write test\n")?;
            f.sync_all()
        });
        let _ = std::fs::remove_file(&probe);
        if let Err(err) = written {
            let _ = std::fs::remove_dir_all(&staging);
            return Err(OutputDirError::NotWritable { path: out, err });
        }
        Ok(Self { out, staging })
    }

    /// The final folder.
    pub fn out(&self) -> &Path {
        &self.out
    }

    /// The staging folder, where the new files are written.
    pub fn staging(&self) -> &Path {
        &self.staging
    }

    /// Replaces `out` by the staging folder in one step and removes the previous result.
    pub fn commit(self) -> std::io::Result<()> {
        if !self.out.exists() {
            return std::fs::rename(&self.staging, &self.out);
        }
        if exchange(&self.staging, &self.out).is_ok() {
            // The staging name now holds the previous result.
            return std::fs::remove_dir_all(&self.staging);
        }
        let old = old_path(&self.out).expect("checked in prepare");
        let _ = std::fs::remove_dir_all(&old);
        std::fs::rename(&self.out, &old)?;
        if let Err(e) = std::fs::rename(&self.staging, &self.out) {
            let _ = std::fs::rename(&old, &self.out);
            return Err(e);
        }
        std::fs::remove_dir_all(&old)
    }

    /// Removes the staging folder; `out` keeps the previous result.
    pub fn discard(self) {
        let _ = std::fs::remove_dir_all(&self.staging);
    }
}

/// Swaps two paths atomically (Linux `renameat2(RENAME_EXCHANGE)`).
#[cfg(target_os = "linux")]
fn exchange(a: &Path, b: &Path) -> std::io::Result<()> {
    use std::os::unix::ffi::OsStrExt;
    let ca = std::ffi::CString::new(a.as_os_str().as_bytes()).map_err(std::io::Error::other)?;
    let cb = std::ffi::CString::new(b.as_os_str().as_bytes()).map_err(std::io::Error::other)?;
    // SAFETY: two valid NUL-terminated paths; the call has no other preconditions.
    let rc = unsafe {
        libc::renameat2(
            libc::AT_FDCWD,
            ca.as_ptr(),
            libc::AT_FDCWD,
            cb.as_ptr(),
            libc::RENAME_EXCHANGE,
        )
    };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

#[cfg(not(target_os = "linux"))]
fn exchange(_: &Path, _: &Path) -> std::io::Result<()> {
    Err(std::io::Error::other("no atomic exchange on this system"))
}

/// Bytes of the files under `dir` (two levels: the staged outputs and the checkpoint folder), 0
/// where unreadable.
pub fn tree_bytes(dir: &Path) -> u64 {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return 0;
    };
    entries
        .flatten()
        .map(|e| match e.metadata() {
            Ok(m) if m.is_dir() => std::fs::read_dir(e.path()).map_or(0, |sub| {
                sub.flatten()
                    .filter_map(|f| f.metadata().ok())
                    .filter(|m| m.is_file())
                    .map(|m| m.len())
                    .sum()
            }),
            Ok(m) => m.len(),
            Err(_) => 0,
        })
        .sum()
}

/// Free bytes, for an unprivileged user, on the file system holding `path` (`None` where unknown).
pub fn disk_free_bytes(path: &Path) -> Option<u64> {
    #[cfg(unix)]
    {
        use std::os::unix::ffi::OsStrExt;
        let c = std::ffi::CString::new(path.as_os_str().as_bytes()).ok()?;
        // SAFETY: `st` is plain old data filled by statvfs on success.
        let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
        // SAFETY: a valid path and a valid out-pointer.
        if unsafe { libc::statvfs(c.as_ptr(), &mut st) } != 0 {
            return None;
        }
        #[allow(clippy::unnecessary_cast)]
        Some((st.f_bavail as u64).saturating_mul(st.f_frsize as u64))
    }
    #[cfg(not(unix))]
    {
        let _ = path;
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn commit_replaces_the_folder_and_discard_keeps_it() {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path().join("out");
        // A first result.
        let d = OutputDir::prepare(&out, false).unwrap();
        std::fs::write(d.staging().join("summary.json"), "old").unwrap();
        std::fs::write(d.staging().join("paths.csv"), "old").unwrap();
        d.commit().unwrap();
        // A second one, discarded: the first is untouched.
        let d = OutputDir::prepare(&out, false).unwrap();
        std::fs::write(d.staging().join("summary.json"), "new").unwrap();
        d.discard();
        assert_eq!(
            std::fs::read_to_string(out.join("summary.json")).unwrap(),
            "old"
        );
        // A third one, committed: the new set, nothing of the old one.
        let d = OutputDir::prepare(&out, false).unwrap();
        std::fs::write(d.staging().join("summary.json"), "new").unwrap();
        d.commit().unwrap();
        assert_eq!(
            std::fs::read_to_string(out.join("summary.json")).unwrap(),
            "new"
        );
        assert!(!out.join("paths.csv").exists());
        assert!(!staging_path(&out).unwrap().exists());
    }

    #[test]
    fn refuses_files_foreign_folders_and_leftover_staging_is_cleared() {
        let tmp = tempfile::tempdir().unwrap();
        let file = tmp.path().join("file");
        std::fs::write(&file, "x").unwrap();
        assert!(matches!(
            OutputDir::prepare(&file, false),
            Err(OutputDirError::NotAFolder(_))
        ));
        assert!(matches!(
            OutputDir::prepare(&file.join("sub"), false),
            Err(OutputDirError::NotCreatable { .. })
        ));
        assert!(matches!(
            OutputDir::prepare(tmp.path(), false),
            Err(OutputDirError::Foreign { entry, .. }) if entry == "file"
        ));
        let out = tmp.path().join("out");
        let staging = staging_path(&out).unwrap();
        std::fs::create_dir(&staging).unwrap();
        std::fs::write(staging.join("timeseries.csv"), "partial").unwrap();
        let d = OutputDir::prepare(&out, false).unwrap();
        assert!(!d.staging().join("timeseries.csv").exists());
    }
}
