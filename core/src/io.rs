//! Atomic file output shared by every writer in the workspace, and the guard that keeps an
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
    let tmp = tempfile::Builder::new()
        .prefix(".loci-tmp-")
        .tempfile_in(dir)?;
    {
        let mut w = BufWriter::new(tmp.as_file());
        fill(&mut w)?;
        w.flush()?;
    }
    tmp.as_file().sync_all()?;
    tmp.persist(path).map_err(|e| e.error)?;
    Ok(())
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
}
