//! # loci-fuzz-checks
//!
//! One function per parser of outside input, each taking arbitrary bytes. A function may
//! return whatever the parser answers — an error is the expected answer to most inputs — but
//! it must never panic, abort, hang or allocate beyond reason; where the parser accepts the
//! input, the function also checks a property of the result (a round trip, a bound), and
//! panics when it does not hold. The fuzz targets in `fuzz/fuzz_targets/` call these under
//! libFuzzer (`cargo +nightly fuzz run NAME`); `tests/seeds.rs` replays every committed seed
//! in `fuzz/seeds/NAME/` on stable, so CI keeps what the fuzzer found.
//!
//! Key design decision: **the checks drive the same entry points the binary uses** — path
//! loaders are given a real file (written to a per-process scratch folder), not a
//! fuzz-only parser that could drift from the real one.

use std::path::PathBuf;
use std::sync::OnceLock;
use std::time::Duration;

/// A check: arbitrary bytes in, a panic only when a property of an accepted input fails.
pub type Check = fn(&[u8]);

/// Every target, by the name of its seed folder and fuzz target.
pub const TARGETS: [(&str, Check); 10] = [
    ("lmap", lmap),
    ("paths_json", paths_json),
    ("annotations_jsonl", annotations_jsonl),
    ("pairs_jsonl", pairs_jsonl),
    ("vlm_extraction_answer", vlm_extraction_answer),
    ("vlm_teacher_answer", vlm_teacher_answer),
    ("plugin_wire", plugin_wire),
    ("model_header", model_header),
    ("trajectory_csv", trajectory_csv),
    ("lua_config", lua_config),
];

/// The Lua loader's limits under fuzzing (the real ones are 10 s and 256 MiB): an endless
/// loop or a string bomb must stop fast, not stall the fuzzer. The limits' own behaviour is
/// tested in `loci-lua` and `tests/experiments.rs`.
pub const LUA_FUZZ_LIMITS: loci_lua::Limits = loci_lua::Limits {
    load_budget: Duration::from_millis(5),
    memory_limit_bytes: 8 << 20,
};

/// A scratch folder of this process (in `/dev/shm` when there is one: no disk I/O).
fn scratch() -> Option<&'static PathBuf> {
    static DIR: OnceLock<Option<PathBuf>> = OnceLock::new();
    DIR.get_or_init(|| {
        let base = std::path::Path::new("/dev/shm");
        let base = if base.is_dir() {
            base.to_path_buf()
        } else {
            std::env::temp_dir()
        };
        let dir = base.join(format!("loci-fuzz-{}", std::process::id()));
        std::fs::create_dir_all(&dir).ok().map(|()| dir)
    })
    .as_ref()
}

/// Writes `data` to the scratch file `name` and returns its path.
fn file(name: &str, data: &[u8]) -> Option<PathBuf> {
    let p = scratch()?.join(name);
    std::fs::write(&p, data).ok().map(|()| p)
}

/// The `.lmap` reader, twice: on the bytes as a file, and on the bytes as a payload behind
/// a valid version-2 header (right length and checksum) — else nearly every mutation stops
/// at the checksum and the decoder and value checks behind it are never reached. Anything
/// accepted saves and loads back to the same map.
pub fn lmap(data: &[u8]) {
    lmap_file(data);
    lmap_file(&framed_v2(data));
}

/// `payload` behind a valid version-2 `.lmap` header.
fn framed_v2(payload: &[u8]) -> Vec<u8> {
    let mut framed = loci_core::map::MAP_MAGIC.to_vec();
    framed.extend_from_slice(&loci_core::map::MAP_FORMAT_VERSION.to_le_bytes());
    framed.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    framed.extend_from_slice(&crc32(payload).to_le_bytes());
    framed.extend_from_slice(payload);
    framed
}

/// CRC-32 (IEEE, reflected, polynomial 0xEDB88320), bit by bit: what `.lmap` stores.
fn crc32(data: &[u8]) -> u32 {
    let mut crc = !0u32;
    for &b in data {
        crc ^= u32::from(b);
        for _ in 0..8 {
            crc = if crc & 1 == 1 {
                (crc >> 1) ^ 0xEDB8_8320
            } else {
                crc >> 1
            };
        }
    }
    !crc
}

fn lmap_file(data: &[u8]) {
    let Ok(map) = loci_core::LandmarkMap::from_bytes(data) else {
        return;
    };
    let Some(p) = file("round.lmap", b"") else {
        return;
    };
    if map.save(&p).is_err() {
        return;
    }
    let back = loci_core::LandmarkMap::load(&p);
    let Ok(back) = back else {
        panic!(
            "a map that loaded does not load after saving: {:?}",
            back.err()
        );
    };
    assert!(back.landmarks() == map.landmarks() && back.bundles() == map.bundles());
    let _ = map.counts();
}

/// Path files (`loci paths` JSON), loaded whole with every check.
pub fn paths_json(data: &[u8]) {
    let Some(p) = file("paths.json", data) else {
        return;
    };
    if let Ok(set) = loci_eval::PathSet::load(&p) {
        for path in &set.paths {
            assert!(path.latlon_deg.len() == path.positions_m.len());
        }
    }
}

/// Annotation JSONL (what `simulate`, `extract` and replay read).
pub fn annotations_jsonl(data: &[u8]) {
    let Some(p) = file("annotations.jsonl", data) else {
        return;
    };
    if let Ok(set) = loci_core::annotations::AnnotationSet::read(&p) {
        assert!(set.records <= data.len());
    }
}

/// Correspondence-pair JSONL, both ways of handling bad lines.
pub fn pairs_jsonl(data: &[u8]) {
    let Some(p) = file("pairs.jsonl", data) else {
        return;
    };
    for bad in [
        loci_core::pairs::BadLines::Fail,
        loci_core::pairs::BadLines::Skip,
    ] {
        let _ = loci_core::pairs::read_pairs(&p, bad);
    }
}

/// The VLM's extraction answer (stage 1).
pub fn vlm_extraction_answer(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let _ = loci_extractor_vlm::answer::ExtractionAnswer::parse(text);
}

/// The VLM teacher's answer (stage 2), for set sizes taken from the first two bytes.
pub fn vlm_teacher_answer(data: &[u8]) {
    let [a, b, rest @ ..] = data else {
        return;
    };
    let Ok(text) = std::str::from_utf8(rest) else {
        return;
    };
    let _ =
        loci_extractor_vlm::answer::TeacherAnswer::parse(text, usize::from(*a), usize::from(*b));
}

/// What crosses the plugin boundary as JSON: a plugin's annotations, a component's
/// configuration (context → grids), an options schema.
pub fn plugin_wire(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(wire) = serde_json::from_str::<Vec<loci_plugin::wire::WireAnnotation>>(text) {
        for w in &wire {
            if let Some(a) = w.to_annotation() {
                let _ = a.tags.to_string();
                assert!(a.bearing_deg.is_none_or(|b| (0.0..360.0).contains(&b)));
            }
        }
    }
    if let Ok(config) = serde_json::from_str::<loci_plugin::PluginConfig>(text) {
        if let Ok(grid) = config.context.cell_grid() {
            assert!(!grid.is_empty());
        }
        let _ = config.context.patch_grid();
        let _ = config.options::<serde_json::Value>();
    }
    let _ = loci_plugin_host::parse_options_schema(text);
}

/// A saved matcher's JSON header, loaded as `matcher train` wrote it (beside weights that
/// are not safetensors): nothing may be allocated from its widths unchecked.
pub fn model_header(data: &[u8]) {
    let Some(weights) = file("model.safetensors", b"not safetensors") else {
        return;
    };
    if file("model.json", data).is_none() {
        return;
    }
    let _ = loci_matcher_learned::saved::read_header(&weights);
    let encoder = loci_matcher_learned::encoder::HashedNgramEncoder::new(64);
    let _ = loci_matcher_learned::saved::load(&weights, &encoder);
}

/// Trajectory CSV (`loci paths --trajectory`).
pub fn trajectory_csv(data: &[u8]) {
    let Some(p) = file("trajectory.csv", data) else {
        return;
    };
    if let Ok(points) = loci_eval::paths::read_trajectory_csv(&p) {
        for q in &points {
            assert!(q.position.lat_deg.is_finite() && q.position.lon_deg.is_finite());
        }
    }
}

/// The Lua experiment loader, in its sandbox, with a short time budget.
pub fn lua_config(data: &[u8]) {
    let Some(p) = file("experiment.lua", data) else {
        return;
    };
    let _ = loci_lua::parse_experiment_with(&p, &LUA_FUZZ_LIMITS);
}

#[cfg(test)]
mod tests {
    #[test]
    fn framing_rebuilds_a_real_map_file_byte_for_byte() {
        // zlib.crc32(b"any payload at all") in Python.
        assert_eq!(super::crc32(b"any payload at all"), 0x56c5_52ff);
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../seeds/lmap/tiny-v2.lmap");
        let file = std::fs::read(path).unwrap_or_else(|e| panic!("{path}: {e}"));
        assert_eq!(super::framed_v2(&file[24..]), file);
    }
}
