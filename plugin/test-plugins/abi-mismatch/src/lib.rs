//! Test fixture: exports only the ABI version symbol, claiming major version 2. A host of
//! major version 1 must refuse it before calling anything else (there is nothing else).

/// ABI 2.0.
#[allow(unsafe_code)]
#[unsafe(no_mangle)]
pub extern "C" fn loci_plugin_abi_version() -> u32 {
    2 << 16
}
