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
    let mut builder = tempfile::Builder::new();
    builder.prefix(".loci-tmp-");
    // Created with 0666 like any new file, so the umask decides (temporary files are 0600
    // by default, which would make every output private whatever the user's umask).
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(std::fs::Permissions::from_mode(0o666));
    }
    let tmp = builder.tempfile_in(dir)?;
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
}
