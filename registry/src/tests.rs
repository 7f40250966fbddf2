//! The registry: names, strict options, defaults, and that a new component is one
//! registration.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use super::*;
use crate::{ComponentOptions, Spec};
use loci_config::ExpertConfig;
use loci_core::{ComponentError, Evidence, Observation};
use serde::Deserialize;

#[test]
fn unknown_names_list_the_known_ones_with_their_origin() {
    let r = Registry::built_in();
    let e = r.get(Kind::Expert, "msn").err().map(|e| e.to_string());
    let e = e.unwrap_or_default();
    assert!(e.contains("unknown expert `msn`"), "{e}");
    assert!(
        e.contains("msm (built in), bearing (built in), oracle (built in)"),
        "{e}"
    );
    assert!(e.contains("no expert plugins registered"), "{e}");
    assert!(r.get(Kind::Matcher, "coarse").is_ok());
    assert!(r.get(Kind::Expert, "coarse").is_err());
}

#[test]
fn a_built_in_name_is_not_a_plugin() {
    let r = Registry::built_in();
    let e = r.plugin(Kind::Expert, Path::new("oracle")).err();
    let e = e.map(|e| e.to_string()).unwrap_or_default();
    assert!(e.contains("expert `oracle` is built in"), "{e}");
}

#[test]
fn paths_and_names_are_told_apart() {
    assert!(is_path(Path::new("target/release/libx.so")));
    assert!(is_path(Path::new(&format!(
        "libx.{}",
        std::env::consts::DLL_EXTENSION
    ))));
    assert!(!is_path(Path::new("road-prior")));
}

#[test]
fn a_missing_library_is_named() {
    let mut r = Registry::built_in();
    let e = r.add_library(Path::new("/nonexistent/libnope.so")).err();
    let e = e.map(|e| e.to_string()).unwrap_or_default();
    assert!(
        e.contains("/nonexistent/libnope.so: no such plugin file"),
        "{e}"
    );
}

#[test]
fn every_built_in_documents_exactly_its_options() {
    let r = Registry::built_in();
    for e in r.entries() {
        let defaults = e.defaults.as_ref().expect("built-ins have defaults");
        let keys: Vec<&str> = defaults.keys().map(String::as_str).collect();
        let mut documented: Vec<&str> = e.docs.iter().map(|(k, _)| k.as_str()).collect();
        documented.sort_unstable();
        let mut keys_sorted = keys.clone();
        keys_sorted.sort_unstable();
        assert_eq!(
            keys_sorted,
            documented,
            "{} {}: documented options differ from its options",
            e.kind.name(),
            e.name
        );
        assert!(e.docs.iter().all(|(_, d)| !d.is_empty()));
    }
}

#[test]
fn options_are_strict_and_completed_with_their_defaults() {
    let r = Registry::built_in();
    let c = ComponentConfig::new("msm").with("threshold", 0.5);
    let got = r.resolve(Kind::Expert, &c, "experts[1]").unwrap();
    assert_eq!(got.options["threshold"], serde_json::json!(0.5));
    assert_eq!(got.options["sigma_l"], serde_json::json!(0.4673));
    assert_eq!(got.options["aggregation"], serde_json::json!("sum"));
    // The nested matcher is resolved too.
    assert_eq!(
        got.options["matcher"],
        serde_json::json!({"type": "learned", "options": {"model": null, "embeddings": null}})
    );
    let bad = ComponentConfig::new("msm").with("treshold", 0.5);
    let e = (r.resolve(Kind::Expert, &bad, "experts[2]").unwrap_err()).chain();
    assert!(
        e.contains("experts[2].options") && e.contains("unknown field `treshold`"),
        "{e}"
    );
    let nested = ComponentConfig::new("msm").with(
        "matcher",
        serde_json::json!({"type": "coarse", "model": "m"}),
    );
    let e = (r.resolve(Kind::Expert, &nested, "experts[1]").unwrap_err()).chain();
    assert!(
        e.contains("experts[1].options.matcher") && e.contains("unknown field `model`"),
        "{e}"
    );
    let choice = ComponentConfig::new("msm").with("aggregation", "mean");
    let e = (r.resolve(Kind::Expert, &choice, "experts[1]").unwrap_err()).chain();
    assert!(e.contains("aggregation") && e.contains("log-odds"), "{e}");
    let replay = ComponentConfig::new("replay");
    let e = (r
        .resolve(Kind::Extractor, &replay, "extractor")
        .unwrap_err())
    .chain();
    assert!(e.contains("needs `annotations`"), "{e}");
}

#[test]
fn resolving_an_experiment_adds_the_default_extractor_only_when_needed() {
    let r = Registry::built_in();
    let mut c = ExperimentConfig::new("m".into(), "p".into(), "o".into());
    r.resolve_config(&mut c).unwrap();
    assert!(c.extractor.is_none());
    assert_eq!(
        c.filter.options["sigma_n_m_per_sqrt_m"],
        serde_json::json!(0.141)
    );
    c.experts
        .push(ExpertConfig::new(ComponentConfig::new("oracle")));
    r.resolve_config(&mut c).unwrap();
    assert!(c.extractor.is_none(), "the oracle reads no annotations");
    c.experts
        .push(ExpertConfig::new(ComponentConfig::new("msm")));
    r.resolve_config(&mut c).unwrap();
    let x = c.extractor.as_ref().unwrap();
    assert_eq!(x.type_name, "simulated");
    assert_eq!(x.options["p_valid"], serde_json::json!(0.809));
    // Resolving twice changes nothing.
    let once = c.clone();
    r.resolve_config(&mut c).unwrap();
    assert_eq!(c, once);
}

// A toy expert: everything it takes to add a component is this one registration.
#[derive(Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
struct ToyOptions {
    /// The patch the toy expert believes in.
    peak_patch: usize,
}

impl ComponentOptions for ToyOptions {}

struct Toy {
    patches: usize,
    peak: usize,
}

impl Expert for Toy {
    fn name(&self) -> &str {
        "toy"
    }
    fn patches(&self) -> usize {
        self.patches
    }
    fn log_likelihood(
        &self,
        _observation: &Observation<'_>,
        patch_ll: &mut [f32],
    ) -> Result<Evidence, ComponentError> {
        for (i, v) in patch_ll.iter_mut().enumerate() {
            *v = if i == self.peak { 0.0 } else { -5.0 };
        }
        Ok(Evidence::Informative)
    }
}

#[test]
fn a_toy_expert_is_one_registration() {
    let mut r = Registry::built_in();
    r.register::<ToyOptions, _>(
        Spec {
            kind: Kind::Expert,
            name: "toy",
            summary: "a test expert",
            needs_annotations: false,
            simulator: false,
        },
        |o, ctx| {
            Ok(Built::Expert(Arc::new(Toy {
                patches: ctx.patches.len(),
                peak: o.peak_patch,
            })))
        },
    );
    let listed: Vec<Value> = r.entries().iter().map(Entry::to_json).collect();
    let toy = listed.iter().find(|e| e["name"] == "toy").unwrap();
    assert_eq!(toy["options"], serde_json::json!({"peak_patch": 0}));
    let mut c = ExperimentConfig::new("m".into(), "p".into(), "o".into());
    c.experts.push(ExpertConfig::new(
        ComponentConfig::new("toy").with("peak_patch", 2),
    ));
    r.resolve_config(&mut c).unwrap();
    // Built through the registry on a tiny real grid.
    let map = Arc::new(LandmarkMap::new(
        loci_core::LocalFrame::new(loci_core::LatLon::new(60.0, 25.0)),
        loci_core::GeoBox {
            west_deg: 24.99,
            south_deg: 59.99,
            east_deg: 25.01,
            north_deg: 60.01,
        },
        loci_core::RectM::new(
            loci_core::PointM::new(0.0, 0.0),
            loci_core::PointM::new(200.0, 200.0),
        ),
        "toy".into(),
        Vec::new(),
    ));
    let patches = PatchGrid::lattice(map.extent_m(), 73.0, 36.5).unwrap();
    let grid = CellGrid::covering(map.extent_m(), 20.0).unwrap();
    let shared = Shared::default();
    let ctx = BuildContext::new(&r, &map, None, &patches, &grid, &shared);
    let e = r.build_expert(&c.experts[0].component(), &ctx).unwrap();
    assert_eq!(e.name(), "toy");
    let mut ll = vec![0.0; patches.len()];
    let pano = loci_core::Panorama::default();
    e.log_likelihood(
        &Observation {
            panorama: &pano,
            annotations: &[],
            history: &[],
        },
        &mut ll,
    )
    .unwrap();
    assert_eq!(ll[2], 0.0);
    assert_eq!(ll[0], -5.0);
}

#[test]
fn widened_f32_numbers_print_as_written() {
    let mut v = serde_json::json!({
        "a": 0.9f32, "b": [0.8f32, 2.5], "c": {"d": 0.1f64}, "n": 7, "big": 1e300
    });
    super::shortest_f32(&mut v);
    assert_eq!(
        v.to_string(),
        r#"{"a":0.9,"b":[0.8,2.5],"big":1e+300,"c":{"d":0.1},"n":7}"#
    );
    // The rewritten number reads back to the same f32.
    assert_eq!(v["a"].as_f64().map(|x| x as f32), Some(0.9f32));
}

/// The Python binding's experts: registered by name at run time, chosen like any expert,
/// refused when the name is taken or malformed, and given no options.
#[test]
fn a_host_expert_is_registered_by_name_and_takes_no_options() {
    struct Flat(usize);
    impl Expert for Flat {
        fn name(&self) -> &str {
            "flat"
        }
        fn patches(&self) -> usize {
            self.0
        }
        fn log_likelihood(
            &self,
            _: &Observation<'_>,
            out: &mut [f32],
        ) -> Result<Evidence, ComponentError> {
            out.fill(0.0);
            Ok(Evidence::Informative)
        }
    }
    let mut r = Registry::built_in();
    r.register_host_expert("flat", "python function `flat`", true, |ctx| {
        Ok(Arc::new(Flat(ctx.patches.len())) as Arc<dyn Expert>)
    })
    .unwrap();
    let e = r.get(Kind::Expert, "flat").unwrap();
    assert_eq!(e.origin(), "python function `flat`");
    assert!(e.needs_annotations && !e.simulator);
    assert_eq!(e.to_json()["origin"], "host");
    assert!(
        r.known(Kind::Expert)
            .contains("flat (python function `flat`)")
    );
    let ok = r
        .resolve(Kind::Expert, &ComponentConfig::new("flat"), "experts[1]")
        .unwrap();
    assert!(ok.options.is_empty());
    let err = r
        .resolve(
            Kind::Expert,
            &ComponentConfig::new("flat").with("alpha", 1.0),
            "experts[1]",
        )
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("takes no options") && err.contains("alpha"),
        "{err}"
    );
    let taken = r
        .register_host_expert("msm", "python function `msm`", true, |_| {
            Ok(Arc::new(Flat(0)) as Arc<dyn Expert>)
        })
        .unwrap_err()
        .to_string();
    assert!(taken.contains("already registered (built in)"), "{taken}");
    for bad in ["", "Flat", "9lives", "a b", &"x".repeat(65)] {
        let e = r
            .register_host_expert(bad, "python function", true, |_| {
                Ok(Arc::new(Flat(0)) as Arc<dyn Expert>)
            })
            .unwrap_err()
            .to_string();
        assert!(e.contains("a-z, 0-9"), "{bad:?}: {e}");
    }
    let e = r
        .plugin(Kind::Expert, Path::new("flat"))
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("not a plugin"), "{e}");
}
