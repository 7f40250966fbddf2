//! Atomic file output shared by every writer in the workspace, output folders that are
//! locked while written and published whole ([`OutputDir`]), and the guard that keeps an
//! output from overwriting one of its command's inputs.

use std::io::{BufWriter, Write};
use std::path::Path;

/// Writes a file through `fill` into a temporary file in the target's directory, flushes and
/// syncs it, then renames it over `path`. If `fill` or any step fails, the temporary file is
/// removed and `path` is left as it was.
pub fn write_atomically<F>(path: &Path, fill: F) -> std::io::Result<()>
where
    F: FnOnce(&mut dyn Write) -> std::io::Result<()>,
{
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let mut builder = tempfile::Builder::new();
    builder.prefix(".loci-tmp-");
    // Created with 0666 like any new file, so the umask decides (temporary files are 0600
    // by default, which would make every output private whatever the user's umask).
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(std::fs::Permissions::from_mode(0o666));
    }
    // A missing parent folder is created (a command that writes one file makes its folder).
    // Errors name the target's folder, never the random temporary name.
    let plain = |e: std::io::Error| match e.raw_os_error() {
        Some(code) => std::io::Error::from_raw_os_error(code),
        None => std::io::Error::new(e.kind(), e.kind().to_string()),
    };
    std::fs::create_dir_all(dir).map_err(plain)?;
    let tmp = builder.tempfile_in(dir).map_err(plain)?;
    {
        let mut w = BufWriter::new(tmp.as_file());
        fill(&mut w)?;
        w.flush()?;
    }
    tmp.as_file().sync_all()?;
    tmp.persist(path).map_err(|e| plain(e.error))?;
    Ok(())
}

/// The lock file every [`OutputDir`] holds; it stays behind (empty but for a pid) and is
/// harmless once its holder exits.
pub const OUTPUT_LOCK_FILE: &str = ".loci-lock";
/// The prefix of the staging folder inside an [`OutputDir`] while its files are written.
pub const STAGING_PREFIX: &str = ".loci-partial-";

/// Errors taking or publishing an [`OutputDir`].
#[derive(Debug, thiserror::Error)]
pub enum OutputDirError {
    /// The folder or its lock file cannot be created or opened.
    #[error("{}: cannot use as an output folder: {source}", dir.display())]
    Io {
        /// The folder.
        dir: std::path::PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// Another process holds the folder's lock.
    #[error("{} is being written by another loci process{}; wait for it to finish or choose another output folder", dir.display(), holder.as_ref().map(|p| format!(" (pid {p})")).unwrap_or_default())]
    Busy {
        /// The folder.
        dir: std::path::PathBuf,
        /// The holder's pid, when its lock file says.
        holder: Option<String>,
    },
    /// Writing or publishing the folder's files failed; the folder's previous contents are
    /// as they were (a failure while writing) or lack the completion marker (a failure while
    /// renaming, which needs no space).
    #[error("{}: {source}", dir.display())]
    Publish {
        /// The folder.
        dir: std::path::PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
}

/// An output folder held for writing: an exclusive advisory lock (`flock`) on
/// [`OUTPUT_LOCK_FILE`] inside it, released when the value is dropped (or the process
/// dies). Two processes never write one folder at the same time: the second gets
/// [`OutputDirError::Busy`] at once.
///
/// Files are written with [`OutputDir::publish`]: all of them into a staging folder inside
/// the output folder first, then renamed into place with the *completion marker* last, after
/// the previous marker was removed. So a folder holding the marker holds one complete set of
/// outputs from one run, and a failed run (no space, a crash, a kill) leaves the previous
/// complete set — or, if it died among the renames, a folder without the marker.
///
/// A folder this value created and never published into is removed again on drop (a run
/// that failed leaves no empty output folder behind).
#[derive(Debug)]
pub struct OutputDir {
    dir: std::path::PathBuf,
    _lock: std::fs::File,
    created: bool,
    published: std::sync::atomic::AtomicBool,
}

impl Drop for OutputDir {
    fn drop(&mut self) {
        if let Ok(mut held) = HELD_OUTPUTS.lock() {
            held.retain(|h| h.dir != self.dir);
        }
        // A staging folder left by a run that failed after [`OutputDir::stage`].
        let _ = std::fs::remove_dir_all(self.staging_path());
        if self.created && !self.published.load(std::sync::atomic::Ordering::Relaxed) {
            let _ = std::fs::remove_file(self.dir.join(OUTPUT_LOCK_FILE));
            let _ = std::fs::remove_dir(&self.dir);
        }
    }
}

/// An output folder this process holds, for [`exit_abandoning_outputs`].
struct HeldOutput {
    dir: std::path::PathBuf,
    created: bool,
}

/// Every [`OutputDir`] held now.
static HELD_OUTPUTS: std::sync::Mutex<Vec<HeldOutput>> = std::sync::Mutex::new(Vec::new());

/// Ends the process with `code` after printing `message` (as `error: …`), leaving every
/// output folder it holds as a failed run leaves it: this process's staging folder removed,
/// and a folder it created and never published into removed with its lock file. For the
/// watchdog that stops a script stuck where it cannot be interrupted (the Lua sandbox's);
/// ordinary failures return errors and unwind instead.
pub fn exit_abandoning_outputs(code: i32, message: &str) -> ! {
    let held = HELD_OUTPUTS
        .lock()
        .map(|h| h.iter().map(|h| (h.dir.clone(), h.created)).collect())
        .unwrap_or_else(|_| Vec::new());
    for (dir, created) in held {
        let _ =
            std::fs::remove_dir_all(dir.join(format!("{STAGING_PREFIX}{}", std::process::id())));
        if created {
            let _ = std::fs::remove_file(dir.join(OUTPUT_LOCK_FILE));
            let _ = std::fs::remove_dir(&dir);
        }
    }
    eprintln!("error: {message}");
    std::process::exit(code)
}

impl OutputDir {
    /// Creates `dir` (and its parents) when missing and takes its lock. Staging folders a
    /// killed process left behind are removed (the lock proves nobody is using them).
    pub fn lock(dir: &Path) -> Result<OutputDir, OutputDirError> {
        let io = |source| OutputDirError::Io {
            dir: dir.to_owned(),
            source,
        };
        if dir.exists() && !dir.is_dir() {
            return Err(io(std::io::Error::other("it exists and is not a folder")));
        }
        let created = !dir.exists();
        std::fs::create_dir_all(dir).map_err(io)?;
        let lock_path = dir.join(OUTPUT_LOCK_FILE);
        let mut file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&lock_path)
            .map_err(io)?;
        match file.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                let holder = std::fs::read_to_string(&lock_path)
                    .ok()
                    .map(|s| s.trim().to_owned())
                    .filter(|s| !s.is_empty() && s.len() < 32);
                return Err(OutputDirError::Busy {
                    dir: dir.to_owned(),
                    holder,
                });
            }
            Err(std::fs::TryLockError::Error(e)) => return Err(io(e)),
        }
        use std::io::Seek;
        file.set_len(0).map_err(io)?;
        file.seek(std::io::SeekFrom::Start(0)).map_err(io)?;
        writeln!(file, "{}", std::process::id()).map_err(io)?;
        if let Ok(entries) = std::fs::read_dir(dir) {
            for e in entries.flatten() {
                if e.file_name().to_string_lossy().starts_with(STAGING_PREFIX) {
                    let _ = std::fs::remove_dir_all(e.path());
                }
            }
        }
        if let Ok(mut held) = HELD_OUTPUTS.lock() {
            held.push(HeldOutput {
                dir: dir.to_owned(),
                created,
            });
        }
        Ok(OutputDir {
            dir: dir.to_owned(),
            _lock: file,
            created,
            published: std::sync::atomic::AtomicBool::new(false),
        })
    }

    /// The folder.
    pub fn path(&self) -> &Path {
        &self.dir
    }

    /// This process's staging folder inside the output folder (made by [`OutputDir::stage`]).
    pub fn staging_path(&self) -> std::path::PathBuf {
        self.dir
            .join(format!("{STAGING_PREFIX}{}", std::process::id()))
    }

    /// Creates the staging folder afresh (emptied when an earlier, failed stage left it) and
    /// returns it: files written there over time (rows streamed while a run goes) are
    /// published together by [`OutputDir::publish_staged`]; until then the output folder's
    /// files are untouched, and the folder is removed when this value is dropped unpublished.
    pub fn stage(&self) -> Result<std::path::PathBuf, OutputDirError> {
        let staging = self.staging_path();
        let _ = std::fs::remove_dir_all(&staging);
        std::fs::create_dir(&staging).map_err(|source| OutputDirError::Publish {
            dir: self.dir.clone(),
            source,
        })?;
        Ok(staging)
    }

    /// Publishes the files of the staging folder ([`OutputDir::stage`]; plain files, no
    /// subfolders) into the output folder as the type docs describe, `marker` (which must be
    /// among them) last.
    pub fn publish_staged(&self, marker: &str) -> Result<(), OutputDirError> {
        let staging = self.staging_path();
        let result = (|| {
            let mut names = Vec::new();
            for e in std::fs::read_dir(&staging)? {
                names.push(e?.file_name());
            }
            if !names.iter().any(|n| n == marker) {
                return Err(std::io::Error::other(format!(
                    "the completion marker {marker} was not written"
                )));
            }
            let old_marker = self.dir.join(marker);
            if old_marker.exists() {
                std::fs::remove_file(&old_marker)?;
            }
            for n in names.iter().filter(|n| *n != marker) {
                std::fs::rename(staging.join(n), self.dir.join(n))?;
            }
            std::fs::rename(staging.join(marker), &old_marker)?;
            self.published
                .store(true, std::sync::atomic::Ordering::Relaxed);
            std::fs::remove_dir(&staging)
        })();
        if result.is_err() {
            let _ = std::fs::remove_dir_all(&staging);
        }
        result.map_err(|source| OutputDirError::Publish {
            dir: self.dir.clone(),
            source,
        })
    }

    /// Writes a set of files through `write`, which gets a staging folder and must put every
    /// file (plain files, no subfolders) there; then publishes them into the output folder as
    /// the type docs describe, `marker` (a file `write` created) last. When `write` fails,
    /// nothing in the output folder changes and its error is returned.
    pub fn publish<E, F>(&self, marker: &str, write: F) -> Result<Result<(), E>, OutputDirError>
    where
        F: FnOnce(&Path) -> Result<(), E>,
    {
        let staging = self.stage()?;
        if let Err(e) = write(&staging) {
            let _ = std::fs::remove_dir_all(&staging);
            return Ok(Err(e));
        }
        self.publish_staged(marker)?;
        Ok(Ok(()))
    }
}

/// Writes `value` as pretty-printed JSON with a final newline, atomically (see
/// [`write_atomically`]).
pub fn write_json_atomically<T: serde::Serialize + ?Sized>(
    path: &Path,
    value: &T,
) -> std::io::Result<()> {
    write_atomically(path, |w| {
        serde_json::to_writer_pretty(&mut *w, value).map_err(std::io::Error::other)?;
        w.write_all(b"\n")
    })
}

/// Reads a text file (JSON, JSONL, CSV) written by any tool: a leading UTF-8 byte-order mark
/// is dropped, and bytes that are not UTF-8 are an `InvalidData` error naming the line and
/// byte where they start.
pub fn read_text(path: &Path) -> std::io::Result<String> {
    let bytes = std::fs::read(path)?;
    let body = bytes.strip_prefix(b"\xef\xbb\xbf").unwrap_or(&bytes);
    match std::str::from_utf8(body) {
        Ok(s) => Ok(s.to_owned()),
        Err(e) => {
            let at = e.valid_up_to();
            let line = body[..at].iter().filter(|&&b| b == b'\n').count() + 1;
            Err(std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                format!("line {line}: not UTF-8 text (byte {at})"),
            ))
        }
    }
}

/// Whether `a` and `b` name the same file: the same device and inode when both exist (so
/// hard links, symbolic links and `./x` vs `x` are caught), else the same path after making
/// each absolute and resolving its existing parent.
pub fn same_file(a: &Path, b: &Path) -> bool {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        if let (Ok(ma), Ok(mb)) = (std::fs::metadata(a), std::fs::metadata(b)) {
            return ma.dev() == mb.dev() && ma.ino() == mb.ino();
        }
    }
    let resolve = |p: &Path| {
        if let Ok(c) = std::fs::canonicalize(p) {
            return c;
        }
        let parent = p.parent().filter(|d| !d.as_os_str().is_empty());
        let dir = parent
            .and_then(|d| std::fs::canonicalize(d).ok())
            .or_else(|| std::env::current_dir().ok())
            .unwrap_or_default();
        dir.join(p.file_name().unwrap_or_default())
    };
    resolve(a) == resolve(b)
}

/// An output that is one of its command's inputs.
#[derive(Debug, thiserror::Error)]
#[error("the output {} is the input given by {flag} ({}): refusing to overwrite an input; choose another output", output.display(), input.display())]
pub struct OutputIsInput {
    /// The output.
    pub output: std::path::PathBuf,
    /// The flag of the input it is.
    pub flag: String,
    /// The input as given.
    pub input: std::path::PathBuf,
}

/// Refuses `output` when it is one of `inputs` (`(flag, path)`, see [`same_file`]).
pub fn refuse_output_over_inputs(
    output: &Path,
    inputs: &[(&str, &Path)],
) -> Result<(), OutputIsInput> {
    for (flag, input) in inputs {
        if same_file(output, input) {
            return Err(OutputIsInput {
                output: output.to_owned(),
                flag: (*flag).to_owned(),
                input: input.to_path_buf(),
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[cfg(unix)]
    #[test]
    fn outputs_get_the_mode_of_any_new_file() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let plain = dir.path().join("plain");
        std::fs::write(&plain, b"x").unwrap();
        let ours = dir.path().join("ours");
        write_atomically(&ours, |w| w.write_all(b"x")).unwrap();
        let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode(&ours), mode(&plain));
    }

    #[test]
    fn text_files_lose_their_bom_and_bad_bytes_name_their_line() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.jsonl");
        std::fs::write(&p, b"\xef\xbb\xbf{\"a\": 1}\n").unwrap();
        assert_eq!(read_text(&p).unwrap(), "{\"a\": 1}\n");
        std::fs::write(&p, b"{}\n{}\n{\"a\": \"\xff\"}\n").unwrap();
        let e = read_text(&p)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(e.contains("line 3") && e.contains("not UTF-8"), "{e}");
    }

    #[test]
    fn outputs_over_inputs_are_refused_through_links_and_spellings() {
        let dir = tempfile::tempdir().unwrap();
        let a = dir.path().join("map.lmap");
        std::fs::write(&a, b"x").unwrap();
        let dotted = dir.path().join(".").join("map.lmap");
        assert!(same_file(&a, &dotted));
        #[cfg(unix)]
        {
            let link = dir.path().join("link.lmap");
            std::os::unix::fs::symlink(&a, &link).unwrap();
            assert!(same_file(&a, &link));
            let hard = dir.path().join("hard.lmap");
            std::fs::hard_link(&a, &hard).unwrap();
            assert!(same_file(&hard, &a));
        }
        let other = dir.path().join("new.lmap");
        assert!(!same_file(&a, &other));
        let e = refuse_output_over_inputs(&dotted, &[("--pbf", &other), ("--map", &a)])
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(e.contains("--map") && e.contains("refusing"), "{e}");
        assert!(refuse_output_over_inputs(&other, &[("--map", &a)]).is_ok());
    }

    #[test]
    fn failure_leaves_no_file_and_keeps_the_old_one() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("out.txt");
        let err = write_atomically(&path, |w| {
            w.write_all(b"partial")?;
            Err(std::io::Error::other("boom"))
        });
        assert!(err.is_err());
        assert!(!path.exists());
        write_atomically(&path, |w| w.write_all(b"old")).unwrap();
        let _ = write_atomically(&path, |_| Err(std::io::Error::other("boom")));
        assert_eq!(std::fs::read(&path).unwrap(), b"old");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn an_output_dir_is_exclusive_and_published_whole_with_its_marker_last() {
        let root = tempfile::tempdir().unwrap();
        let dir = root.path().join("run");
        let held = OutputDir::lock(&dir).unwrap();
        let busy = OutputDir::lock(&dir)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(
            busy.contains("being written by another loci process")
                && busy.contains(&format!("pid {}", std::process::id())),
            "{busy}"
        );
        let write = |a: &'static [u8]| {
            move |stage: &Path| -> std::io::Result<()> {
                std::fs::write(stage.join("steps.csv"), a)?;
                std::fs::write(stage.join("summary.json"), a)
            }
        };
        held.publish("summary.json", write(b"one"))
            .unwrap()
            .unwrap();
        assert_eq!(std::fs::read(dir.join("steps.csv")).unwrap(), b"one");
        // A failure while writing (no space, say) changes nothing that was published.
        let r = held
            .publish("summary.json", |stage: &Path| -> std::io::Result<()> {
                std::fs::write(stage.join("steps.csv"), b"two, half")?;
                Err(std::io::Error::from_raw_os_error(28))
            })
            .unwrap();
        assert!(r.is_err());
        assert_eq!(std::fs::read(dir.join("steps.csv")).unwrap(), b"one");
        assert_eq!(std::fs::read(dir.join("summary.json")).unwrap(), b"one");
        // A set without its marker is refused and leaves the previous set.
        let e = held
            .publish("summary.json", |stage: &Path| {
                std::fs::write(stage.join("steps.csv"), b"x")
            })
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(e.contains("completion marker"), "{e}");
        assert_eq!(std::fs::read(dir.join("summary.json")).unwrap(), b"one");
        held.publish("summary.json", write(b"three"))
            .unwrap()
            .unwrap();
        assert_eq!(std::fs::read(dir.join("summary.json")).unwrap(), b"three");
        let mut names: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        assert_eq!(names, [OUTPUT_LOCK_FILE, "steps.csv", "summary.json"]);
        drop(held);
        // Released on drop; a killed run's staging folder is cleared by the next holder.
        std::fs::create_dir(dir.join(format!("{STAGING_PREFIX}999999"))).unwrap();
        let again = OutputDir::lock(&dir).unwrap();
        assert!(!dir.join(format!("{STAGING_PREFIX}999999")).exists());
        drop(again);
        let file = root.path().join("file");
        std::fs::write(&file, b"x").unwrap();
        assert!(OutputDir::lock(&file).is_err());
        // A folder created for a run that then failed is gone again; an existing one stays.
        let fresh = root.path().join("never-published");
        drop(OutputDir::lock(&fresh).unwrap());
        assert!(!fresh.exists());
        assert!(dir.exists());
    }

    #[test]
    fn a_missing_folder_is_created_and_errors_never_name_the_temporary_file() {
        let dir = tempfile::tempdir().unwrap();
        let deep = dir.path().join("a/b/out.json");
        write_json_atomically(&deep, &1).unwrap();
        assert!(deep.exists());
        let blocked = dir.path().join("a/b/out.json/inner.json");
        let e = write_json_atomically(&blocked, &1)
            .err()
            .unwrap()
            .to_string();
        assert!(!e.contains(".loci-tmp"), "{e}");
    }
}
