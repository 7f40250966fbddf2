//! The far-field expert's options: `{ type = "bearing", … }` in Lua and the registry. Each
//! field's doc comment is its documentation line.

use crate::{
    BearingOptions, DEFAULT_FLOOR, DEFAULT_KAPPA, DEFAULT_MAX_CANDIDATES, DEFAULT_THRESHOLD,
};
use loci_config::ComponentConfig;
use serde::{Deserialize, Serialize};

/// Options of `{ type = "bearing", … }`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct BearingExpertOptions {
    /// The matcher that finds each far annotation's candidates, a component table
    /// `{ type = NAME, … }` (default learned, the shipped model).
    pub matcher: ComponentConfig,
    /// Von Mises concentration κ of the bearing error, in (0, 1e5] (κ ≈ 1/σ², σ in radians;
    /// fit by `loci fit-sigma --expert bearing`).
    pub kappa: f64,
    /// Probability in (0, 1) that a far annotation is none of its candidates (uniform bearing).
    pub floor: f64,
    /// Matcher score a candidate needs, in (0, 1].
    #[serde(serialize_with = "loci_config::f32_shortest")]
    pub threshold: f32,
    /// Most candidates per far annotation (the best-scoring), 1..=4096.
    pub max_candidates: usize,
}

impl Default for BearingExpertOptions {
    fn default() -> Self {
        BearingExpertOptions {
            matcher: ComponentConfig::new(loci_config::DEFAULT_MATCHER),
            kappa: DEFAULT_KAPPA,
            floor: DEFAULT_FLOOR,
            threshold: DEFAULT_THRESHOLD,
            max_candidates: DEFAULT_MAX_CANDIDATES,
        }
    }
}

impl BearingExpertOptions {
    /// The expert's numeric options (the matcher is built by the caller).
    pub fn bearing_options(&self) -> BearingOptions {
        BearingOptions {
            kappa: self.kappa,
            floor: self.floor,
            threshold: self.threshold,
            max_candidates: self.max_candidates,
        }
    }
}
