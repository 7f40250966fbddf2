//! Opening a plugin library: file and ABI checks, its info, options schema and manifest, and
//! configured instances.

use crate::instance::{
    Instance, PluginExpert, PluginExtractor, PluginFilter, PluginMatcher, lstr, peek, take,
};
use crate::manifest::{parse_manifest, parse_options_schema};
use crate::{PluginError, PluginMeta, check_elf};
use loci_plugin::abi::{
    ABI_MAJOR, Handle, Kind, LociStr, PluginInfo, STATUS_OK, SYMBOL_ABI_VERSION, SYMBOL_CREATE,
    SYMBOL_INFO, SYMBOL_MANIFEST, SYMBOL_OPTIONS_SCHEMA, Status, VTable,
};
use loci_plugin::wire::PluginConfig;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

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
        if let Ok(schema) = unsafe { lib.get::<extern "C" fn() -> LociStr>(SYMBOL_OPTIONS_SCHEMA) }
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
        if let Ok(manifest) = unsafe { lib.get::<extern "C" fn() -> LociStr>(SYMBOL_MANIFEST) } {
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
