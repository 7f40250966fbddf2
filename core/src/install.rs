//! Where the bundled files are — the data extracts (`data/`) and the models (`models/`) —
//! found one documented way, independent of the working directory:
//!
//! 1. `$LOCI_DATA_DIR` / `$LOCI_MODELS_DIR` when set;
//! 2. else the install root: the nearest folder above the running executable that holds
//!    `models/fetch.sh` (for a build, the repository: `target/release/loci` → `../..`);
//! 3. else the repository this binary was built from, when it still exists.
//!
//! The working directory is never searched for models, and no script is ever run from it or
//! from an input's folder: only the install root's own `models/fetch.sh` fetches missing
//! models ([`fetch_script`]). A data path given on the command line that exists is used as
//! given; a default `data/…` path that does not exist there is looked up here.

use std::path::{Path, PathBuf};

/// Overrides the models folder.
pub const MODELS_DIR_VAR: &str = "LOCI_MODELS_DIR";
/// Overrides the data folder.
pub const DATA_DIR_VAR: &str = "LOCI_DATA_DIR";

/// Whether `dir` looks like an install root (it holds `models/fetch.sh`).
fn is_root(dir: &Path) -> bool {
    dir.join("models").join("fetch.sh").is_file()
}

/// The install root (see the module docs), `None` when neither the executable's folders nor
/// the build's repository hold one.
pub fn install_root() -> Option<PathBuf> {
    // Found once per process: the executable does not move while it runs.
    static ROOT: std::sync::OnceLock<Option<PathBuf>> = std::sync::OnceLock::new();
    ROOT.get_or_init(find_install_root).clone()
}

fn find_install_root() -> Option<PathBuf> {
    let exe = std::env::current_exe().ok();
    let exe = exe.and_then(|e| e.canonicalize().ok());
    if let Some(found) = exe
        .as_deref()
        .and_then(|e| e.ancestors().skip(1).find(|d| is_root(d)))
    {
        return Some(found.to_owned());
    }
    // The repository this crate was compiled in (core/ is one folder below it).
    let built = Path::new(env!("CARGO_MANIFEST_DIR")).parent()?;
    is_root(built).then(|| built.to_owned())
}

/// The models folder: `$LOCI_MODELS_DIR`, else the install root's `models/`, else `models`
/// (nothing found: a path whose absence the caller reports).
pub fn models_dir() -> PathBuf {
    if let Some(d) = std::env::var_os(MODELS_DIR_VAR) {
        return PathBuf::from(d);
    }
    install_root().map_or_else(|| PathBuf::from("models"), |r| r.join("models"))
}

/// The script that may fetch missing models into [`models_dir`]: the install root's own
/// `models/fetch.sh`, and only when the models folder is that root's (with
/// `$LOCI_MODELS_DIR` set, nothing is fetched: the script writes beside itself).
pub fn fetch_script() -> Option<PathBuf> {
    if std::env::var_os(MODELS_DIR_VAR).is_some() {
        return None;
    }
    install_root().map(|r| r.join("models").join("fetch.sh"))
}

/// A bundled data file named `data/<name>` (the form the defaults use): `path` itself when
/// it exists, else `<$LOCI_DATA_DIR or the install root's data/>/<name>`; `path` unchanged
/// when it names no bundled file (so the caller's error names it).
pub fn data_file(path: &Path) -> PathBuf {
    if path.exists() {
        return path.to_owned();
    }
    let Ok(name) = path.strip_prefix("data") else {
        return path.to_owned();
    };
    let dir = match std::env::var_os(DATA_DIR_VAR) {
        Some(d) => PathBuf::from(d),
        None => match install_root() {
            Some(r) => r.join("data"),
            None => return path.to_owned(),
        },
    };
    dir.join(name)
}

/// Where [`data_file`] looks for `path`, for messages.
pub fn data_file_places(path: &Path) -> String {
    let found = data_file(path);
    if found == path {
        path.display().to_string()
    } else {
        format!("{} or {}", path.display(), found.display())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_install_root_is_found_from_the_executable_not_the_working_directory() {
        let root = install_root().unwrap();
        assert!(root.join("models/fetch.sh").is_file());
        assert!(root.join("data/helsinki.osm.pbf").is_file());
        // Unit tests run in core/, where there is no data/: the default still resolves.
        assert!(!Path::new("data/helsinki.osm.pbf").exists());
        let f = data_file(Path::new("data/helsinki.osm.pbf"));
        assert_eq!(f, root.join("data/helsinki.osm.pbf"));
        assert!(f.is_file());
        // A path that is not a bundled default is left as given.
        assert_eq!(data_file(Path::new("mine.pbf")), Path::new("mine.pbf"));
    }
}
