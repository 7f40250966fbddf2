#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| loci_fuzz_checks::paths_json(data));
