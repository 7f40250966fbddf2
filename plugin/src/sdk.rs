//! The plugin author's side: implement the core trait and [`Configure`], then export the
//! type in one line with [`crate::export_expert!`], [`crate::export_extractor!`],
//! [`crate::export_matcher!`] or [`crate::export_filter!`].
//!
//! Every generated entry point runs inside `catch_unwind`: a panic becomes a
//! [`STATUS_PANIC`] status carrying its message, never an unwind across the boundary.

#![allow(unsafe_code)] // Raw pointers from the host are only dereferenced here, checked for null.

use crate::abi::{Handle, LociBuf, LociStr, STATUS_ERROR, STATUS_OK, STATUS_PANIC, Status, VTable};
use crate::wire::{PluginConfig, WireAnnotation, WireObservation, WirePanorama, WireTags};
use loci_core::{
    Annotation, Evidence, Expert, Extractor, Filter, Matcher, Observation, Panorama, PastPanorama,
    TagBundle, VectorM,
};
use std::ffi::c_void;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::Mutex;

/// Building a component from its [`PluginConfig`].
pub trait Configure: Sized + Send + Sync + 'static {
    /// The options this plugin accepts, as a JSON object `{"name": {"default": value, "doc":
    /// "one line"}, …}` (ABI 1.1, exported as `loci_plugin_options_schema`). When it is not
    /// empty the host validates a configuration's options against it — an unknown key is an
    /// error naming it — fills in the defaults (so `loci print-config` shows them) and lists
    /// them in `loci plugin list`. A `null` default marks a required option (left out when
    /// not given, so `configure` names it). Empty (the default): options are passed through as
    /// given.
    /// A schema that is not valid JSON makes the host refuse the library.
    ///
    /// A plugin with an options type writes [`Configure::options_schema`] instead (derived
    /// from the type); this constant is what that method returns by default.
    const OPTIONS_SCHEMA: &'static str = "";
    /// The options schema (the format of [`Configure::OPTIONS_SCHEMA`]), computed once when
    /// the host first asks. Default: [`Configure::OPTIONS_SCHEMA`]. A plugin whose options are
    /// one serde type derives it with [`crate::options_schema`]; an error (the type is not a
    /// struct of named fields) makes the host refuse the library, naming it.
    fn options_schema() -> Result<String, String> {
        Ok(Self::OPTIONS_SCHEMA.to_owned())
    }
    /// Whether this component is a simulator: it makes observations from the ground truth
    /// (the true pose of each panorama) instead of the panorama itself. Exported in the
    /// manifest (ABI 1.2, `loci_plugin_manifest`); only a simulator is handed
    /// `true_position_m`, a run on recorded paths refuses it unless
    /// `--allow-simulated-on-recorded`, and `summary.json` names it under
    /// `evaluation.truth_seen_by`. Default: not a simulator.
    const SIMULATOR: bool = false;
    /// Configures an instance; the error names what is wrong with the options or context.
    fn configure(config: &PluginConfig) -> Result<Self, String>;
}

/// The text `loci_plugin_options_schema` returns for `T`: its schema, or on an error (or a
/// panic) a text that is not JSON and names the problem, so the host refuses the library
/// with that message.
#[doc(hidden)]
pub fn options_schema_text<T: Configure>() -> String {
    match catch_unwind(T::options_schema) {
        Ok(Ok(s)) => s,
        Ok(Err(m)) => format!("options schema error: {m}"),
        Err(p) => format!("options schema error: {}", panic_message(p)),
    }
}

/// A buffer from bytes (ownership passes to the receiver, who returns it to [`free_buf`]).
pub fn buf(bytes: Vec<u8>) -> LociBuf {
    let mut bytes = std::mem::ManuallyDrop::new(bytes);
    LociBuf {
        ptr: bytes.as_mut_ptr(),
        len: bytes.len(),
        cap: bytes.capacity(),
    }
}

/// Frees a buffer made by [`buf`].
///
/// # Safety
/// `b` comes from [`buf`] in this library and is freed once.
pub unsafe extern "C" fn free_buf(b: LociBuf) {
    if !b.ptr.is_null() {
        // SAFETY: `b` was produced by `buf` in this library from a Vec<u8> with this
        // pointer, length and capacity, and is freed exactly once.
        drop(unsafe { Vec::from_raw_parts(b.ptr, b.len, b.cap) });
    }
}

fn ok() -> Status {
    Status {
        code: STATUS_OK,
        message: buf(Vec::new()),
    }
}

fn err(message: impl Into<String>) -> Status {
    Status {
        code: STATUS_ERROR,
        message: buf(message.into().into_bytes()),
    }
}

fn panic_message(p: Box<dyn std::any::Any + Send>) -> String {
    if let Some(s) = p.downcast_ref::<&str>() {
        format!("panicked: {s}")
    } else if let Some(s) = p.downcast_ref::<String>() {
        format!("panicked: {s}")
    } else {
        "panicked".into()
    }
}

/// Runs `f`, turning an error into [`STATUS_ERROR`] and a panic into [`STATUS_PANIC`].
pub fn guard(f: impl FnOnce() -> Result<(), String>) -> Status {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(Ok(())) => ok(),
        Ok(Err(m)) => err(m),
        Err(p) => Status {
            code: STATUS_PANIC,
            message: buf(panic_message(p).into_bytes()),
        },
    }
}

fn str_of<'a>(s: LociStr) -> Result<&'a str, String> {
    if s.len == 0 {
        return Ok("");
    }
    if s.ptr.is_null() {
        return Err("null string".into());
    }
    // SAFETY: the host passes a pointer to `len` initialised bytes that outlive the call.
    let bytes = unsafe { std::slice::from_raw_parts(s.ptr, s.len) };
    std::str::from_utf8(bytes).map_err(|e| format!("not UTF-8: {e}"))
}

fn json<T: serde::de::DeserializeOwned>(s: LociStr, what: &str) -> Result<T, String> {
    serde_json::from_str(str_of(s)?).map_err(|e| format!("bad {what} JSON: {e}"))
}

/// The generated `loci_plugin_create` body.
///
/// # Safety
/// `handle` and `table` must be valid for writes (the host passes pointers to locals).
pub unsafe fn create<T: Configure>(
    config: LociStr,
    handle: *mut Handle,
    table: *mut *const VTable,
    vtable: &'static VTable,
) -> Status {
    guard(|| {
        if handle.is_null() || table.is_null() {
            return Err("null output pointer".into());
        }
        // The table first: with it the host can free an error message.
        // SAFETY: checked non-null above; the host owns these locals.
        unsafe { *table = vtable };
        let cfg: PluginConfig = json(config, "configuration")?;
        let instance = Box::new(T::configure(&cfg)?);
        // SAFETY: as above.
        unsafe { *handle = Box::into_raw(instance).cast::<c_void>() };
        Ok(())
    })
}

fn inst<'a, T>(h: Handle) -> Result<&'a T, String> {
    if h.is_null() {
        return Err("null instance".into());
    }
    // SAFETY: `h` came from `create::<T>` of this library and is alive until `destroy`.
    Ok(unsafe { &*h.cast::<T>() })
}

/// `destroy` for `T`.
///
/// # Safety
/// `h` is a live handle from `create::<T>` of this library; pointers are valid for the
/// stated lengths for the duration of the call.
pub unsafe extern "C" fn destroy<T>(h: Handle) {
    let _ = catch_unwind(AssertUnwindSafe(|| {
        if !h.is_null() {
            // SAFETY: `h` came from `Box::into_raw` in `create::<T>` and is destroyed once.
            drop(unsafe { Box::from_raw(h.cast::<T>()) });
        }
    }));
}

/// `describe` for an expert.
///
/// # Safety
/// `h` is a live handle from `create::<T>` of this library; pointers are valid for the
/// stated lengths for the duration of the call.
pub unsafe extern "C" fn describe_expert<T: Expert>(h: Handle) -> LociBuf {
    catch_unwind(AssertUnwindSafe(|| {
        inst::<T>(h).map(|t| t.describe()).unwrap_or_default()
    }))
    .map(|s| buf(s.into_bytes()))
    .unwrap_or_else(|_| buf(Vec::new()))
}

/// `describe` for any other component: its name.
///
/// # Safety
/// `h` is a live handle from `create::<T>` of this library; pointers are valid for the
/// stated lengths for the duration of the call.
pub unsafe extern "C" fn describe_named<T: Named>(h: Handle) -> LociBuf {
    catch_unwind(AssertUnwindSafe(|| {
        inst::<T>(h).map(|t| t.plugin_name()).unwrap_or_default()
    }))
    .map(|s| buf(s.into_bytes()))
    .unwrap_or_else(|_| buf(Vec::new()))
}

/// The registry name of a component (all four traits have one).
pub trait Named {
    /// The name.
    fn plugin_name(&self) -> String;
}

/// Adapter giving [`Named`] to a component; used by the export macros.
pub struct Wrap<T>(pub T);

impl<T: Extractor> Named for Wrap<T> {
    fn plugin_name(&self) -> String {
        self.0.name().to_owned()
    }
}

/// A filter behind a lock (the ABI's calls take `&self`; filters mutate).
pub struct FilterCell<T>(pub Mutex<T>);

impl<T: Filter> Named for FilterCell<T> {
    fn plugin_name(&self) -> String {
        self.0
            .lock()
            .map(|f| f.name().to_owned())
            .unwrap_or_default()
    }
}

/// `expert_patches` for `T`.
///
/// # Safety
/// `h` is a live handle from `create::<T>` of this library; pointers are valid for the
/// stated lengths for the duration of the call.
pub unsafe extern "C" fn expert_patches<T: Expert>(h: Handle) -> u64 {
    catch_unwind(AssertUnwindSafe(|| {
        inst::<T>(h).map(|t| t.patches() as u64).unwrap_or(0)
    }))
    .unwrap_or(0)
}

/// `expert_log_likelihood` for `T`.
///
/// # Safety
/// `h` is a live handle from `create::<T>` of this library; pointers are valid for the
/// stated lengths for the duration of the call.
pub unsafe extern "C" fn expert_log_likelihood<T: Expert>(
    h: Handle,
    observation: LociStr,
    out: *mut f32,
    len: usize,
    informative: *mut u8,
) -> Status {
    guard(|| {
        let t = inst::<T>(h)?;
        if out.is_null() || informative.is_null() {
            return Err("null output".into());
        }
        let obs: WireObservation = json(observation, "observation")?;
        let panorama = Panorama::from(&obs.panorama);
        let annotations: Vec<Annotation> = obs
            .annotations
            .iter()
            .filter_map(WireAnnotation::to_annotation)
            .collect();
        let history: Vec<PastPanorama> = obs
            .history
            .iter()
            .filter_map(crate::wire::WirePast::to_past)
            .collect();
        // SAFETY: the host passes a buffer of `len` f32 it owns for the call.
        let out = unsafe { std::slice::from_raw_parts_mut(out, len) };
        let ev = t
            .log_likelihood(
                &Observation {
                    panorama: &panorama,
                    annotations: &annotations,
                    history: &history,
                },
                out,
            )
            .map_err(|e| e.to_string())?;
        // SAFETY: checked non-null above.
        unsafe { *informative = u8::from(ev == Evidence::Informative) };
        Ok(())
    })
}

/// `extractor_extract` for `T`.
///
/// # Safety
/// `h` is a live handle from `create::<T>` of this library; pointers are valid for the
/// stated lengths for the duration of the call.
pub unsafe extern "C" fn extractor_extract<T: Extractor>(
    h: Handle,
    panorama: LociStr,
    out: *mut LociBuf,
) -> Status {
    guard(|| {
        let t = &inst::<Wrap<T>>(h)?.0;
        if out.is_null() {
            return Err("null output".into());
        }
        let p: WirePanorama = json(panorama, "panorama")?;
        let anns = t.extract(&Panorama::from(&p)).map_err(|e| e.to_string())?;
        let wire: Vec<WireAnnotation> = anns.iter().map(WireAnnotation::from).collect();
        let bytes = serde_json::to_vec(&wire).map_err(|e| e.to_string())?;
        // SAFETY: checked non-null above.
        unsafe { *out = buf(bytes) };
        Ok(())
    })
}

/// A matcher with the bundles of the last `set_bundles`.
pub struct MatcherCell<T> {
    /// The matcher.
    pub matcher: T,
    /// The map bundles.
    pub bundles: Mutex<std::sync::Arc<Vec<TagBundle>>>,
}

impl<T: Matcher> Named for MatcherCell<T> {
    fn plugin_name(&self) -> String {
        self.matcher.name().to_owned()
    }
}

/// `matcher_set_bundles` for `T`.
///
/// # Safety
/// `h` is a live handle from `create::<T>` of this library; pointers are valid for the
/// stated lengths for the duration of the call.
pub unsafe extern "C" fn matcher_set_bundles<T: Matcher>(h: Handle, bundles: LociStr) -> Status {
    guard(|| {
        let t = inst::<MatcherCell<T>>(h)?;
        let wire: Vec<WireTags> = json(bundles, "bundles")?;
        let b: Vec<TagBundle> = wire.iter().map(|t| TagBundle::pruned(t.iter())).collect();
        *t.bundles.lock().map_err(|_| "lock poisoned")? = std::sync::Arc::new(b);
        Ok(())
    })
}

/// `matcher_score` for `T`.
///
/// # Safety
/// `h` is a live handle from `create::<T>` of this library; pointers are valid for the
/// stated lengths for the duration of the call.
pub unsafe extern "C" fn matcher_score<T: Matcher>(
    h: Handle,
    annotations: LociStr,
    threshold: f32,
    out: *mut f32,
    len: usize,
) -> Status {
    guard(|| {
        let t = inst::<MatcherCell<T>>(h)?;
        if out.is_null() && len > 0 {
            return Err("null output".into());
        }
        let wire: Vec<WireTags> = json(annotations, "annotations")?;
        let anns: Vec<TagBundle> = wire.iter().map(|t| TagBundle::pruned(t.iter())).collect();
        let bundles = t.bundles.lock().map_err(|_| "lock poisoned")?.clone();
        let out: &mut [f32] = if len == 0 {
            &mut []
        } else {
            // SAFETY: the host passes a buffer of `len` f32 it owns for the call.
            unsafe { std::slice::from_raw_parts_mut(out, len) }
        };
        t.matcher
            .score_at_least(&anns, &bundles, threshold, out)
            .map_err(|e| e.to_string())
    })
}

fn with_filter<T: Filter, R>(h: Handle, f: impl FnOnce(&mut T) -> R) -> Result<R, String> {
    let cell = inst::<FilterCell<T>>(h)?;
    let mut g = cell
        .0
        .lock()
        .map_err(|_| "filter lock poisoned".to_string())?;
    Ok(f(&mut g))
}

/// `filter_predict` for `T`.
///
/// # Safety
/// `h` is a live handle from `create::<T>` of this library; pointers are valid for the
/// stated lengths for the duration of the call.
pub unsafe extern "C" fn filter_predict<T: Filter>(h: Handle, dx: f64, dy: f64) -> Status {
    guard(|| {
        with_filter::<T, _>(h, |f| f.predict(VectorM::new(dx, dy)))?.map_err(|e| e.to_string())
    })
}

/// `filter_update` for `T`.
///
/// # Safety
/// `h` is a live handle from `create::<T>` of this library; pointers are valid for the
/// stated lengths for the duration of the call.
pub unsafe extern "C" fn filter_update<T: Filter>(h: Handle, ll: *const f32, len: usize) -> Status {
    guard(|| {
        if ll.is_null() && len > 0 {
            return Err("null likelihood".into());
        }
        let ll: &[f32] = if len == 0 {
            &[]
        } else {
            // SAFETY: the host passes `len` initialised f32 it owns for the call.
            unsafe { std::slice::from_raw_parts(ll, len) }
        };
        with_filter::<T, _>(h, |f| f.update(ll))?.map_err(|e| e.to_string())
    })
}

/// `filter_estimate` for `T`.
///
/// # Safety
/// `h` is a live handle from `create::<T>` of this library; pointers are valid for the
/// stated lengths for the duration of the call.
pub unsafe extern "C" fn filter_estimate<T: Filter>(h: Handle, out: *mut f64) -> Status {
    guard(|| {
        if out.is_null() {
            return Err("null output".into());
        }
        let e = with_filter::<T, _>(h, |f| f.estimate())?.map_err(|e| e.to_string())?;
        // SAFETY: the host passes a buffer of 4 f64.
        let out = unsafe { std::slice::from_raw_parts_mut(out, 4) };
        out.copy_from_slice(&[e.mean_m.x, e.mean_m.y, e.mode_m.x, e.mode_m.y]);
        Ok(())
    })
}

/// `filter_mass_within` for `T` (NaN on failure).
///
/// # Safety
/// `h` is a live handle from `create::<T>` of this library; pointers are valid for the
/// stated lengths for the duration of the call.
pub unsafe extern "C" fn filter_mass_within<T: Filter>(h: Handle, x: f64, y: f64, r: f64) -> f64 {
    catch_unwind(AssertUnwindSafe(|| {
        with_filter::<T, _>(h, |f| f.mass_within(loci_core::PointM::new(x, y), r))
            .ok()
            .and_then(Result::ok)
            .unwrap_or(f64::NAN)
    }))
    .unwrap_or(f64::NAN)
}

/// A table with only the common entries; the export macros fill in their kind's.
pub const fn base_table(
    destroy: unsafe extern "C" fn(Handle),
    describe: unsafe extern "C" fn(Handle) -> LociBuf,
) -> VTable {
    VTable {
        size: std::mem::size_of::<VTable>(),
        destroy,
        free_buf,
        describe,
        expert_patches: None,
        expert_log_likelihood: None,
        extractor_extract: None,
        matcher_set_bundles: None,
        matcher_score: None,
        filter_predict: None,
        filter_update: None,
        filter_estimate: None,
        filter_mass_within: None,
    }
}

impl<T: Extractor + Configure> Configure for Wrap<T> {
    const OPTIONS_SCHEMA: &'static str = T::OPTIONS_SCHEMA;
    const SIMULATOR: bool = T::SIMULATOR;
    fn options_schema() -> Result<String, String> {
        T::options_schema()
    }
    fn configure(c: &PluginConfig) -> Result<Self, String> {
        T::configure(c).map(Wrap)
    }
}

impl<T: Matcher + Configure> Configure for MatcherCell<T> {
    const OPTIONS_SCHEMA: &'static str = T::OPTIONS_SCHEMA;
    const SIMULATOR: bool = T::SIMULATOR;
    fn options_schema() -> Result<String, String> {
        T::options_schema()
    }
    fn configure(c: &PluginConfig) -> Result<Self, String> {
        Ok(MatcherCell {
            matcher: T::configure(c)?,
            bundles: Default::default(),
        })
    }
}

impl<T: Filter + Configure> Configure for FilterCell<T> {
    const OPTIONS_SCHEMA: &'static str = T::OPTIONS_SCHEMA;
    const SIMULATOR: bool = T::SIMULATOR;
    fn options_schema() -> Result<String, String> {
        T::options_schema()
    }
    fn configure(c: &PluginConfig) -> Result<Self, String> {
        T::configure(c).map(|f| FilterCell(Mutex::new(f)))
    }
}

/// The exported symbols (the three required ones, the options schema and the manifest) for type `$t` of
/// kind `$kind` with table `$table`.
#[doc(hidden)]
#[macro_export]
macro_rules! __export_common {
    ($inner:ty, $kind:expr, $name:expr, $version:expr, $description:expr, $table:expr) => {
        /// The loci-plugin ABI version this library was built against.
        #[allow(unsafe_code)]
        #[unsafe(no_mangle)]
        pub extern "C" fn loci_plugin_abi_version() -> u32 {
            $crate::abi::ABI_VERSION
        }

        /// Kind, name, version and description of this plugin.
        #[allow(unsafe_code)]
        #[unsafe(no_mangle)]
        pub extern "C" fn loci_plugin_info() -> $crate::abi::PluginInfo {
            const NAME: &str = $name;
            const VERSION: &str = $version;
            const DESCRIPTION: &str = $description;
            $crate::abi::PluginInfo {
                abi_version: $crate::abi::ABI_VERSION,
                kind: $kind as u32,
                name: $crate::abi::LociStr {
                    ptr: NAME.as_ptr(),
                    len: NAME.len(),
                },
                version: $crate::abi::LociStr {
                    ptr: VERSION.as_ptr(),
                    len: VERSION.len(),
                },
                description: $crate::abi::LociStr {
                    ptr: DESCRIPTION.as_ptr(),
                    len: DESCRIPTION.len(),
                },
            }
        }

        /// The options schema of this plugin (JSON; empty when it declares none).
        #[allow(unsafe_code)]
        #[unsafe(no_mangle)]
        pub extern "C" fn loci_plugin_options_schema() -> $crate::abi::LociStr {
            static SCHEMA: ::std::sync::OnceLock<::std::string::String> =
                ::std::sync::OnceLock::new();
            let schema = SCHEMA.get_or_init($crate::sdk::options_schema_text::<$inner>);
            $crate::abi::LociStr {
                ptr: schema.as_ptr(),
                len: schema.len(),
            }
        }

        /// The manifest of this plugin (JSON): whether it is a simulator.
        #[allow(unsafe_code)]
        #[unsafe(no_mangle)]
        pub extern "C" fn loci_plugin_manifest() -> $crate::abi::LociStr {
            const MANIFEST: &str = if <$inner as $crate::sdk::Configure>::SIMULATOR {
                r#"{"simulator": true}"#
            } else {
                r#"{"simulator": false}"#
            };
            $crate::abi::LociStr {
                ptr: MANIFEST.as_ptr(),
                len: MANIFEST.len(),
            }
        }

        /// Configures one instance from its JSON configuration.
        ///
        /// # Safety
        /// `config` points to `len` bytes; `handle` and `table` are valid for writes.
        #[allow(unsafe_code)]
        #[unsafe(no_mangle)]
        pub unsafe extern "C" fn loci_plugin_create(
            config: $crate::abi::LociStr,
            handle: *mut $crate::abi::Handle,
            table: *mut *const $crate::abi::VTable,
        ) -> $crate::abi::Status {
            static TABLE: $crate::abi::VTable = $table;
            // SAFETY: the host passes pointers to its own locals.
            unsafe { $crate::sdk::create::<$inner>(config, handle, table, &TABLE) }
        }
    };
}

/// Exports an [`loci_core::Expert`] that implements [`Configure`]:
/// `export_expert!(RoadPrior, "road-prior", env!("CARGO_PKG_VERSION"), "one line");`
#[macro_export]
macro_rules! export_expert {
    ($t:ty, $name:expr, $version:expr, $description:expr) => {
        $crate::__export_common!(
            $t,
            $crate::abi::Kind::Expert,
            $name,
            $version,
            $description,
            $crate::abi::VTable {
                expert_patches: Some($crate::sdk::expert_patches::<$t>),
                expert_log_likelihood: Some($crate::sdk::expert_log_likelihood::<$t>),
                ..$crate::sdk::base_table(
                    $crate::sdk::destroy::<$t>,
                    $crate::sdk::describe_expert::<$t>,
                )
            }
        );
    };
}

/// Exports an [`loci_core::Extractor`] that implements [`Configure`].
#[macro_export]
macro_rules! export_extractor {
    ($t:ty, $name:expr, $version:expr, $description:expr) => {
        $crate::__export_common!(
            $crate::sdk::Wrap<$t>,
            $crate::abi::Kind::Extractor,
            $name,
            $version,
            $description,
            $crate::abi::VTable {
                extractor_extract: Some($crate::sdk::extractor_extract::<$t>),
                ..$crate::sdk::base_table(
                    $crate::sdk::destroy::<$crate::sdk::Wrap<$t>>,
                    $crate::sdk::describe_named::<$crate::sdk::Wrap<$t>>,
                )
            }
        );
    };
}

/// Exports a [`loci_core::Matcher`] that implements [`Configure`].
#[macro_export]
macro_rules! export_matcher {
    ($t:ty, $name:expr, $version:expr, $description:expr) => {
        $crate::__export_common!(
            $crate::sdk::MatcherCell<$t>,
            $crate::abi::Kind::Matcher,
            $name,
            $version,
            $description,
            $crate::abi::VTable {
                matcher_set_bundles: Some($crate::sdk::matcher_set_bundles::<$t>),
                matcher_score: Some($crate::sdk::matcher_score::<$t>),
                ..$crate::sdk::base_table(
                    $crate::sdk::destroy::<$crate::sdk::MatcherCell<$t>>,
                    $crate::sdk::describe_named::<$crate::sdk::MatcherCell<$t>>,
                )
            }
        );
    };
}

/// Exports a [`loci_core::Filter`] that implements [`Configure`].
#[macro_export]
macro_rules! export_filter {
    ($t:ty, $name:expr, $version:expr, $description:expr) => {
        $crate::__export_common!(
            $crate::sdk::FilterCell<$t>,
            $crate::abi::Kind::Filter,
            $name,
            $version,
            $description,
            $crate::abi::VTable {
                filter_predict: Some($crate::sdk::filter_predict::<$t>),
                filter_update: Some($crate::sdk::filter_update::<$t>),
                filter_estimate: Some($crate::sdk::filter_estimate::<$t>),
                filter_mass_within: Some($crate::sdk::filter_mass_within::<$t>),
                ..$crate::sdk::base_table(
                    $crate::sdk::destroy::<$crate::sdk::FilterCell<$t>>,
                    $crate::sdk::describe_named::<$crate::sdk::FilterCell<$t>>,
                )
            }
        );
    };
}
