//! The host's side: open a library with `libloading`, check its ABI version before anything
//! else, read its info, configure instances, and use them through the core traits.
//!
//! Invariant: every instance holds an `Arc` of its library, so a library is never unloaded
//! while an instance made from it is alive.

#![allow(unsafe_code)] // Calls into the loaded library through its checked function table.

use crate::abi::{
    ABI_MAJOR, ABI_VERSION, Handle, Kind, LociBuf, LociStr, PluginInfo, STATUS_OK, STATUS_PANIC,
    SYMBOL_ABI_VERSION, SYMBOL_CREATE, SYMBOL_INFO, SYMBOL_MANIFEST, SYMBOL_OPTIONS_SCHEMA, Status,
    VTable,
};
use crate::wire::{PluginConfig, WireAnnotation, WireObservation, WirePanorama, tags_of};
use loci_core::{
    Annotation, ComponentError, Estimate, Evidence, Expert, Extractor, Filter, FilterError,
    Matcher, Observation, Panorama, PointM, TagBundle, VectorM,
};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// Errors loading or configuring a plugin. Each names the library file.
#[derive(Debug, thiserror::Error)]
pub enum PluginError {
    /// No file at the path.
    #[error("{}: no such plugin file", path.display())]
    NotFound {
        /// The path.
        path: PathBuf,
    },
    /// The file is not a loadable library.
    #[error("{}: not a loadable plugin library: {message}", path.display())]
    NotALibrary {
        /// The path.
        path: PathBuf,
        /// The loader's message.
        message: String,
    },
    /// A required symbol is missing.
    #[error("{}: not a LOCI plugin: symbol `{symbol}` is missing", path.display())]
    MissingSymbol {
        /// The path.
        path: PathBuf,
        /// The symbol.
        symbol: String,
    },
    /// The plugin was built against another ABI major version.
    #[error(
        "{}: plugin ABI version {}.{} is incompatible with this host's {}.{} (rebuild the plugin against loci-plugin {}.x)",
        path.display(), found >> 16, found & 0xffff, ABI_VERSION >> 16, ABI_VERSION & 0xffff, ABI_MAJOR
    )]
    AbiMismatch {
        /// The path.
        path: PathBuf,
        /// The plugin's version word.
        found: u32,
    },
    /// The plugin's info is malformed or of an unknown kind.
    #[error("{}: bad plugin info: {message}", path.display())]
    BadInfo {
        /// The path.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The plugin is of another kind than asked for.
    #[error("{}: plugin `{name}` is {} {found}, not {} {}", path.display(), article(found), article(expected.name()), expected.name())]
    WrongKind {
        /// The path.
        path: PathBuf,
        /// Its name.
        name: String,
        /// Asked for.
        expected: Kind,
        /// What it is.
        found: &'static str,
    },
    /// `configure` failed.
    #[error("{}: plugin `{name}` failed to configure: {message}", path.display())]
    Configure {
        /// The path.
        path: PathBuf,
        /// Its name.
        name: String,
        /// The plugin's message.
        message: String,
    },
}

fn article(word: &str) -> &'static str {
    if word.starts_with(['a', 'e', 'i', 'o', 'u']) {
        "an"
    } else {
        "a"
    }
}

/// What `loci plugin info` prints.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct PluginMeta {
    /// Registry name.
    pub name: String,
    /// The plugin's own version.
    pub version: String,
    /// Kind.
    pub kind: &'static str,
    /// ABI version as `major.minor`.
    pub abi_version: String,
    /// One line.
    pub description: String,
    /// The options it accepts, `{"name": {"default": …, "doc": …}}`, when it declares them
    /// (ABI 1.1 `loci_plugin_options_schema`); `None` when it declares none.
    pub options_schema: Option<serde_json::Map<String, serde_json::Value>>,
    /// Whether its manifest (ABI 1.2 `loci_plugin_manifest`) declares it a simulator; false
    /// without a manifest. Only a simulator is handed the true pose of a panorama.
    pub simulator: bool,
}

/// An opened plugin library.
pub struct PluginLibrary {
    lib: Arc<libloading::Library>,
    path: PathBuf,
    kind: Kind,
    meta: PluginMeta,
}

fn read_str(s: LociStr) -> Option<String> {
    if s.len == 0 {
        return Some(String::new());
    }
    if s.ptr.is_null() {
        return None;
    }
    // SAFETY: the plugin's info strings are static byte ranges of `len` bytes.
    let b = unsafe { std::slice::from_raw_parts(s.ptr, s.len) };
    std::str::from_utf8(b).ok().map(str::to_owned)
}

fn lstr(s: &str) -> LociStr {
    LociStr {
        ptr: s.as_ptr(),
        len: s.len(),
    }
}

/// Checks that `path` is a whole ELF file: its header, program headers, every loadable
/// segment's file range and the section header table lie inside the file. Only the layout is
/// checked (64- and 32-bit, either byte order); a file that passes can still fail to load,
/// with the loader's own message. Off Linux nothing is checked.
pub fn check_elf(path: &Path) -> Result<(), String> {
    if !cfg!(target_os = "linux") {
        return Ok(());
    }
    use std::io::{Read, Seek, SeekFrom};
    // Only the ELF header and the program header table are read (not the whole library,
    // which `dlopen` maps right after).
    let mut file = std::fs::File::open(path).map_err(|e| format!("cannot read it: {e}"))?;
    let size = file
        .metadata()
        .map_err(|e| format!("cannot read it: {e}"))?
        .len();
    let mut read_range = |at: u64, len: u64| -> Result<Vec<u8>, String> {
        let mut buf = vec![0u8; usize::try_from(len).map_err(|_| "range out of bounds")?];
        file.seek(SeekFrom::Start(at))
            .and_then(|_| file.read_exact(&mut buf))
            .map_err(|e| format!("cannot read it: {e}"))?;
        Ok(buf)
    };
    let head = read_range(0, size.min(64))?;
    if head.len() < 16 || &head[..4] != b"\x7fELF" {
        return Err("not an ELF shared library (no ELF header)".into());
    }
    let wide = match head[4] {
        1 => false,
        2 => true,
        c => return Err(format!("not an ELF shared library (class {c})")),
    };
    let little = match head[5] {
        1 => true,
        2 => false,
        d => return Err(format!("not an ELF shared library (data encoding {d})")),
    };
    // Field `at..at + n` of `buf` (which starts at file offset `base`), in the file's order.
    let field = |buf: &[u8], base: u64, at: u64, n: usize| -> Result<u64, String> {
        let b = at
            .checked_sub(base)
            .and_then(|d| usize::try_from(d).ok())
            .and_then(|i| buf.get(i..i.saturating_add(n)))
            .filter(|b| b.len() == n)
            .ok_or_else(|| {
                format!("truncated: {size} bytes, the ELF layout needs more (offset {at})")
            })?;
        let mut v = 0u64;
        for k in 0..n {
            let byte = if little { b[n - 1 - k] } else { b[k] };
            v = (v << 8) | u64::from(byte);
        }
        Ok(v)
    };
    let read = |at: u64, n: usize| field(&head, 0, at, n);
    // (e_phoff, e_shoff, e_phentsize, e_phnum, e_shentsize, e_shnum) offsets and widths.
    let (phoff, shoff, phentsize, phnum, shentsize, shnum) = if wide {
        (
            read(32, 8)?,
            read(40, 8)?,
            read(54, 2)?,
            read(56, 2)?,
            read(58, 2)?,
            read(60, 2)?,
        )
    } else {
        (
            read(28, 4)?,
            read(32, 4)?,
            read(42, 2)?,
            read(44, 2)?,
            read(46, 2)?,
            read(48, 2)?,
        )
    };
    let inside = |off: u64, len: u64| off.checked_add(len).is_some_and(|end| end <= size);
    let table = phentsize.saturating_mul(phnum);
    if !inside(phoff, table) {
        return Err(format!(
            "truncated or corrupt: its program headers ({phnum} × {phentsize} bytes at {phoff}) lie past the end of the file ({size} bytes)"
        ));
    }
    if shnum > 0 && !inside(shoff, shentsize.saturating_mul(shnum)) {
        return Err(format!(
            "truncated or corrupt: its section headers ({shnum} × {shentsize} bytes at {shoff}) lie past the end of the file ({size} bytes)"
        ));
    }
    // At most 65,535 × 65,535 bytes by the header's field widths, and inside the file.
    let headers = read_range(phoff, table)?;
    for i in 0..phnum {
        let h = phoff + i * phentsize;
        let kind = field(&headers, phoff, h, 4)?;
        if kind != 1 {
            continue; // PT_LOAD only
        }
        let (offset, filesz) = if wide {
            (
                field(&headers, phoff, h + 8, 8)?,
                field(&headers, phoff, h + 32, 8)?,
            )
        } else {
            (
                field(&headers, phoff, h + 4, 4)?,
                field(&headers, phoff, h + 16, 4)?,
            )
        };
        if !inside(offset, filesz) {
            return Err(format!(
                "truncated or corrupt: loadable segment {i} ({filesz} bytes at {offset}) lies past the end of the file ({size} bytes)"
            ));
        }
    }
    Ok(())
}

impl PluginLibrary {
    /// Opens `path` and checks it: file present, loadable, the ABI symbol present and of this
    /// host's major version (checked before any other call), then its info.
    pub fn open(path: &Path) -> Result<PluginLibrary, PluginError> {
        if !path.is_file() {
            return Err(PluginError::NotFound {
                path: path.to_owned(),
            });
        }
        // A truncated or corrupt file can crash the process inside `dlopen` (SIGBUS when the
        // loader touches a mapped page past the end of the file): check its layout first.
        check_elf(path).map_err(|message| PluginError::NotALibrary {
            path: path.to_owned(),
            message,
        })?;
        // `Library::new` searches the system path for bare names: always pass a path.
        let load_path = if path.components().count() == 1 {
            Path::new(".").join(path)
        } else {
            path.to_owned()
        };
        // SAFETY: loading runs the library's initialisers; plugins are trusted code the user
        // asked for by path.
        let lib = unsafe { libloading::Library::new(&load_path) }.map_err(|e| {
            PluginError::NotALibrary {
                path: path.to_owned(),
                message: e.to_string(),
            }
        })?;
        let missing = |symbol: &[u8]| PluginError::MissingSymbol {
            path: path.to_owned(),
            symbol: String::from_utf8_lossy(symbol).into_owned(),
        };
        // SAFETY: the symbol's type is fixed by the ABI for every major version.
        let version = unsafe { lib.get::<extern "C" fn() -> u32>(SYMBOL_ABI_VERSION) }
            .map_err(|_| missing(SYMBOL_ABI_VERSION))?;
        let found = version();
        if found >> 16 != ABI_MAJOR {
            return Err(PluginError::AbiMismatch {
                path: path.to_owned(),
                found,
            });
        }
        // SAFETY: the ABI major version matches, so the signature is the one we declare.
        let info = unsafe { lib.get::<extern "C" fn() -> PluginInfo>(SYMBOL_INFO) }
            .map_err(|_| missing(SYMBOL_INFO))?;
        // SAFETY: as above.
        unsafe { lib.get::<CreateFn>(SYMBOL_CREATE) }.map_err(|_| missing(SYMBOL_CREATE))?;
        let info = info();
        let bad = |message: String| PluginError::BadInfo {
            path: path.to_owned(),
            message,
        };
        let kind =
            Kind::from_u32(info.kind).ok_or_else(|| bad(format!("unknown kind {}", info.kind)))?;
        let text = |s| read_str(s).ok_or_else(|| bad("a string is not UTF-8".into()));
        let meta = PluginMeta {
            name: text(info.name)?,
            version: text(info.version)?,
            kind: kind.name(),
            abi_version: format!("{}.{}", info.abi_version >> 16, info.abi_version & 0xffff),
            description: text(info.description)?,
            options_schema: None,
            simulator: false,
        };
        if meta.name.is_empty() {
            return Err(bad("empty name".into()));
        }
        let mut meta = meta;
        // SAFETY: an optional symbol of ABI 1.1 with the signature declared here.
        if let Ok(schema) =
            unsafe { lib.get::<extern "C" fn() -> crate::abi::LociStr>(SYMBOL_OPTIONS_SCHEMA) }
        {
            let text =
                read_str(schema()).ok_or_else(|| bad("the options schema is not UTF-8".into()))?;
            if !text.trim().is_empty() {
                meta.options_schema = Some(
                    parse_options_schema(&text)
                        .map_err(|m| bad(format!("its options schema is not valid: {m}")))?,
                );
            }
        }
        // SAFETY: an optional symbol of ABI 1.2 with the signature declared here.
        if let Ok(manifest) =
            unsafe { lib.get::<extern "C" fn() -> crate::abi::LociStr>(SYMBOL_MANIFEST) }
        {
            let text =
                read_str(manifest()).ok_or_else(|| bad("the manifest is not UTF-8".into()))?;
            meta.simulator = parse_manifest(&text)
                .map_err(|m| bad(format!("its manifest is not valid: {m}")))?;
        }
        Ok(PluginLibrary {
            lib: Arc::new(lib),
            path: path.to_owned(),
            kind,
            meta,
        })
    }

    /// Name, version, kind, ABI version, description.
    pub fn meta(&self) -> &PluginMeta {
        &self.meta
    }

    /// The kind.
    pub fn kind(&self) -> Kind {
        self.kind
    }

    /// The library file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn instantiate(&self, expected: Kind, config: &PluginConfig) -> Result<Instance, PluginError> {
        if self.kind != expected {
            return Err(PluginError::WrongKind {
                path: self.path.clone(),
                name: self.meta.name.clone(),
                expected,
                found: self.kind.name(),
            });
        }
        let fail = |message: String| PluginError::Configure {
            path: self.path.clone(),
            name: self.meta.name.clone(),
            message,
        };
        let json = serde_json::to_string(config).map_err(|e| fail(e.to_string()))?;
        // SAFETY: checked in `open`.
        let create =
            unsafe { self.lib.get::<CreateFn>(SYMBOL_CREATE) }.map_err(|e| fail(e.to_string()))?;
        let mut handle: Handle = std::ptr::null_mut();
        let mut table: *const VTable = std::ptr::null();
        // SAFETY: `json` outlives the call; the outputs are our locals.
        let status = unsafe { create(lstr(&json), &mut handle, &mut table) };
        if table.is_null() {
            // Without a table there is no `free_buf`: the message is read and left to the
            // plugin (a few bytes, on a failure that stops the experiment).
            let msg = peek(&status.message);
            return Err(fail(if msg.is_empty() {
                "no function table returned".into()
            } else {
                msg
            }));
        }
        // SAFETY: `table` points to the plugin's static table.
        let t = unsafe { &*table };
        let code = status.code;
        let msg = take(t, status.message);
        if code != STATUS_OK || handle.is_null() {
            return Err(fail(if msg.is_empty() {
                "unknown error".into()
            } else {
                msg
            }));
        }
        if t.size < std::mem::size_of::<VTable>() {
            return Err(fail(format!(
                "function table has {} bytes, this host needs {}",
                t.size,
                std::mem::size_of::<VTable>()
            )));
        }
        // SAFETY: `handle` is the live instance `create` just returned.
        let describe = take(t, unsafe { (t.describe)(handle) });
        Ok(Instance {
            _lib: self.lib.clone(),
            handle,
            table,
            name: self.meta.name.clone(),
            describe,
        })
    }

    /// A configured expert.
    pub fn expert(&self, config: &PluginConfig) -> Result<PluginExpert, PluginError> {
        let i = self.instantiate(Kind::Expert, config)?;
        // SAFETY: the instance's own handle.
        let patches = i
            .table()
            .expert_patches
            .map_or(0, |f| unsafe { f(i.handle) }) as usize;
        Ok(PluginExpert { i, patches })
    }

    /// A configured extractor.
    pub fn extractor(&self, config: &PluginConfig) -> Result<PluginExtractor, PluginError> {
        Ok(PluginExtractor(self.instantiate(Kind::Extractor, config)?))
    }

    /// A configured matcher.
    pub fn matcher(&self, config: &PluginConfig) -> Result<PluginMatcher, PluginError> {
        Ok(PluginMatcher {
            i: self.instantiate(Kind::Matcher, config)?,
            bundles_key: Mutex::new(None),
        })
    }

    /// A configured filter.
    pub fn filter(&self, config: &PluginConfig) -> Result<PluginFilter, PluginError> {
        Ok(PluginFilter(self.instantiate(Kind::Filter, config)?))
    }
}

type CreateFn = unsafe extern "C" fn(LociStr, *mut Handle, *mut *const VTable) -> Status;

fn peek(b: &LociBuf) -> String {
    if b.ptr.is_null() || b.len == 0 {
        return String::new();
    }
    // SAFETY: a plugin buffer of `len` initialised bytes, not yet freed.
    String::from_utf8_lossy(unsafe { std::slice::from_raw_parts(b.ptr, b.len) }).into_owned()
}

fn take(t: &VTable, b: LociBuf) -> String {
    let s = peek(&b);
    // SAFETY: `b` came from this table's plugin and is freed once.
    unsafe { (t.free_buf)(b) };
    s
}

/// One configured plugin instance.
struct Instance {
    _lib: Arc<libloading::Library>,
    handle: Handle,
    table: *const VTable,
    name: String,
    describe: String,
}

// SAFETY: plugin types are `Send + Sync` (the SDK requires it of `Configure`); the handle is
// only used through the table, and filters are behind the plugin-side lock.
unsafe impl Send for Instance {}
// SAFETY: as above.
unsafe impl Sync for Instance {}

impl Instance {
    fn table(&self) -> &VTable {
        // SAFETY: the table is static in the library, which `_lib` keeps loaded.
        unsafe { &*self.table }
    }

    fn check(&self, status: Status) -> Result<(), ComponentError> {
        let code = status.code;
        let msg = take(self.table(), status.message);
        match code {
            STATUS_OK => Ok(()),
            STATUS_PANIC => Err(ComponentError::new(&self.name, format!("plugin {msg}"))),
            _ => Err(ComponentError::new(&self.name, msg)),
        }
    }

    fn missing(&self, entry: &str) -> ComponentError {
        ComponentError::new(&self.name, format!("plugin has no `{entry}` entry"))
    }
}

impl Drop for Instance {
    fn drop(&mut self) {
        // SAFETY: the handle is live and destroyed exactly once, here.
        unsafe { (self.table().destroy)(self.handle) };
    }
}

/// Parses a plugin manifest (ABI 1.2): a JSON object with an optional boolean `simulator`
/// (empty text: no declarations); returns whether the plugin is a simulator.
pub fn parse_manifest(text: &str) -> Result<bool, String> {
    if text.trim().is_empty() {
        return Ok(false);
    }
    let v: serde_json::Value = serde_json::from_str(text).map_err(|e| e.to_string())?;
    let Some(m) = v.as_object() else {
        return Err(format!("expected a JSON object, got {v}"));
    };
    if let Some(k) = m.keys().find(|k| k.as_str() != "simulator") {
        return Err(format!("unknown key `{k}` (known: simulator)"));
    }
    match m.get("simulator") {
        None => Ok(false),
        Some(serde_json::Value::Bool(b)) => Ok(*b),
        Some(other) => Err(format!("`simulator` must be true or false, got {other}")),
    }
}

/// Parses an options schema: a JSON object whose every value is an object with a
/// `default` (any JSON) and an optional string `doc`.
pub fn parse_options_schema(
    text: &str,
) -> Result<serde_json::Map<String, serde_json::Value>, String> {
    let v: serde_json::Value = serde_json::from_str(text).map_err(|e| format!("not JSON: {e}"))?;
    let serde_json::Value::Object(m) = v else {
        return Err(format!("expected a JSON object of options, got {v}"));
    };
    for (k, spec) in &m {
        let ok = spec.as_object().is_some_and(|o| {
            o.contains_key("default")
                && o.get("doc").is_none_or(serde_json::Value::is_string)
                && o.keys().all(|k| k == "default" || k == "doc")
        });
        if !ok {
            return Err(format!(
                "option `{k}`: expected {{\"default\": …, \"doc\": \"…\"}}, got {spec}"
            ));
        }
    }
    Ok(m)
}

/// A plugin expert as an [`Expert`].
pub struct PluginExpert {
    i: Instance,
    patches: usize,
}

impl Expert for PluginExpert {
    fn name(&self) -> &str {
        &self.i.name
    }
    fn describe(&self) -> String {
        format!("{} [plugin]", self.i.describe)
    }
    fn patches(&self) -> usize {
        self.patches
    }
    fn log_likelihood(
        &self,
        observation: &Observation<'_>,
        patch_ll: &mut [f32],
    ) -> Result<Evidence, ComponentError> {
        let f = self
            .i
            .table()
            .expert_log_likelihood
            .ok_or_else(|| self.i.missing("expert_log_likelihood"))?;
        let wire = WireObservation {
            panorama: WirePanorama::from(observation.panorama),
            annotations: observation
                .annotations
                .iter()
                .map(WireAnnotation::from)
                .collect(),
        };
        let json = serde_json::to_string(&wire)
            .map_err(|e| ComponentError::new(&self.i.name, e.to_string()))?;
        let mut informative = 0u8;
        // SAFETY: the instance's own handle; the buffers passed are ours and outlive the call.
        self.i.check(unsafe {
            f(
                self.i.handle,
                lstr(&json),
                patch_ll.as_mut_ptr(),
                patch_ll.len(),
                &mut informative,
            )
        })?;
        Ok(if informative == 1 {
            Evidence::Informative
        } else {
            Evidence::Uninformative
        })
    }
}

/// A plugin extractor as an [`Extractor`].
pub struct PluginExtractor(Instance);

impl Extractor for PluginExtractor {
    fn name(&self) -> &str {
        &self.0.name
    }
    fn extract(&self, panorama: &Panorama) -> Result<Vec<Annotation>, ComponentError> {
        let f = self
            .0
            .table()
            .extractor_extract
            .ok_or_else(|| self.0.missing("extractor_extract"))?;
        let json = serde_json::to_string(&WirePanorama::from(panorama))
            .map_err(|e| ComponentError::new(&self.0.name, e.to_string()))?;
        let mut out = LociBuf {
            ptr: std::ptr::null_mut(),
            len: 0,
            cap: 0,
        };
        // SAFETY: the instance's own handle; the buffers passed are ours and outlive the call.
        self.0
            .check(unsafe { f(self.0.handle, lstr(&json), &mut out) })?;
        let text = take(self.0.table(), out);
        let wire: Vec<WireAnnotation> = serde_json::from_str(&text).map_err(|e| {
            ComponentError::new(
                &self.0.name,
                format!("plugin returned bad annotations: {e}"),
            )
        })?;
        Ok(wire.iter().map(Annotation::from).collect())
    }
}

/// A plugin matcher as a [`Matcher`]. The bundles are sent once per bundle slice (keyed by
/// its address and length) and kept by the plugin.
pub struct PluginMatcher {
    i: Instance,
    bundles_key: Mutex<Option<(usize, usize)>>,
}

impl Matcher for PluginMatcher {
    fn name(&self) -> &str {
        &self.i.name
    }
    fn score(
        &self,
        annotations: &[TagBundle],
        bundles: &[TagBundle],
        scores: &mut [f32],
    ) -> Result<(), ComponentError> {
        self.score_at_least(annotations, bundles, 0.0, scores)
    }
    fn score_at_least(
        &self,
        annotations: &[TagBundle],
        bundles: &[TagBundle],
        threshold: f32,
        scores: &mut [f32],
    ) -> Result<(), ComponentError> {
        loci_core::traits::check_scores_len(
            &self.i.name,
            annotations.len(),
            bundles.len(),
            scores,
        )?;
        let t = self.i.table();
        let (set, score) = match (t.matcher_set_bundles, t.matcher_score) {
            (Some(a), Some(b)) => (a, b),
            _ => return Err(self.i.missing("matcher_score")),
        };
        let err = |e: &dyn std::fmt::Display| ComponentError::new(&self.i.name, e.to_string());
        {
            let mut key = self.bundles_key.lock().map_err(|e| err(&e))?;
            let k = (bundles.as_ptr() as usize, bundles.len());
            if *key != Some(k) {
                let wire: Vec<_> = bundles.iter().map(tags_of).collect();
                let json = serde_json::to_string(&wire).map_err(|e| err(&e))?;
                // SAFETY: the instance's own handle; the buffers passed are ours and outlive the call.
                self.i.check(unsafe { set(self.i.handle, lstr(&json)) })?;
                *key = Some(k);
            }
        }
        let wire: Vec<_> = annotations.iter().map(tags_of).collect();
        let json = serde_json::to_string(&wire).map_err(|e| err(&e))?;
        // SAFETY: the instance's own handle; the buffers passed are ours and outlive the call.
        self.i.check(unsafe {
            score(
                self.i.handle,
                lstr(&json),
                threshold,
                scores.as_mut_ptr(),
                scores.len(),
            )
        })
    }
}

/// A plugin filter as a [`Filter`].
pub struct PluginFilter(Instance);

impl Filter for PluginFilter {
    fn name(&self) -> &str {
        &self.0.name
    }
    fn predict(&mut self, odometry_m: VectorM) -> Result<(), FilterError> {
        let f = self
            .0
            .table()
            .filter_predict
            .ok_or_else(|| self.0.missing("filter_predict"))?;
        // SAFETY: the instance's own handle; the buffers passed are ours and outlive the call.
        Ok(self
            .0
            .check(unsafe { f(self.0.handle, odometry_m.x, odometry_m.y) })?)
    }
    fn update(&mut self, cell_ll: &[f32]) -> Result<(), FilterError> {
        let f = self
            .0
            .table()
            .filter_update
            .ok_or_else(|| self.0.missing("filter_update"))?;
        Ok(self
            .0
            // SAFETY: the instance's own handle; the buffers passed are ours and outlive the call.
            .check(unsafe { f(self.0.handle, cell_ll.as_ptr(), cell_ll.len()) })?)
    }
    fn estimate(&self) -> Result<Estimate, FilterError> {
        let f = self
            .0
            .table()
            .filter_estimate
            .ok_or_else(|| self.0.missing("filter_estimate"))?;
        let mut out = [f64::NAN; 4];
        // SAFETY: the instance's own handle; the buffer passed is ours, 4 f64 as the ABI says.
        self.0
            .check(unsafe { f(self.0.handle, out.as_mut_ptr()) })?;
        if out.iter().any(|v| !v.is_finite()) {
            return Err(ComponentError::new(
                &self.0.name,
                format!("filter_estimate returned a non-finite estimate {out:?}"),
            )
            .into());
        }
        Ok(Estimate {
            mean_m: PointM::new(out[0], out[1]),
            mode_m: PointM::new(out[2], out[3]),
        })
    }
    fn mass_within(&self, point_m: PointM, radius_m: f64) -> Result<f64, FilterError> {
        let f = self
            .0
            .table()
            .filter_mass_within
            .ok_or_else(|| self.0.missing("filter_mass_within"))?;
        // SAFETY: the instance's handle.
        let m = unsafe { f(self.0.handle, point_m.x, point_m.y, radius_m) };
        // The ABI entry returns NaN when the plugin failed or panicked.
        if !(0.0..=1.0 + 1e-6).contains(&m) {
            return Err(ComponentError::new(
                &self.0.name,
                format!(
                    "filter_mass_within({:.1}, {:.1}, r = {radius_m} m) failed (returned {m}; NaN means the plugin reported an error or panicked)",
                    point_m.x, point_m.y
                ),
            )
            .into());
        }
        Ok(m)
    }
}

#[cfg(test)]
mod tests {
    use super::parse_manifest;

    #[test]
    fn a_manifest_declares_a_simulator_strictly() {
        assert_eq!(parse_manifest(""), Ok(false));
        assert_eq!(parse_manifest("{}"), Ok(false));
        assert_eq!(parse_manifest(r#"{"simulator": false}"#), Ok(false));
        assert_eq!(parse_manifest(r#"{"simulator": true}"#), Ok(true));
        for bad in [
            r#"{"simulator": "yes"}"#,
            r#"{"simulatr": true}"#,
            "[true]",
            "{",
        ] {
            assert!(parse_manifest(bad).is_err(), "{bad}");
        }
    }
}
