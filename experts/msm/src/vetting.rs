//! Vetting annotations over time (docs/far-field.md "Vetting"): a landmark that is really
//! there is usually reported again from the next panoramas; a hallucination usually is not.
//!
//! Rule: a near annotation is **vetted** when one of the path's panoramas of the last
//! `window_m` metres travelled (odometry, never the truth; the current panorama excluded)
//! holds a near annotation of the same landmark ([`same_landmark`]); a vetted annotation
//! weighs 1 in the MSM expert's patch scores, any other `unseen_weight` (its uniqueness weight
//! times the factor). The window looks back only: the localizer runs online. Off by default
//! (`window_m = 0`) until the measurement says it helps (docs/far-field.md).

use loci_core::tags::is_category_key;
use loci_core::{Annotation, PastPanorama};
use serde::{Deserialize, Serialize};

/// Default factor of an annotation not seen in the window.
pub const DEFAULT_UNSEEN_WEIGHT: f64 = 0.5;
/// Longest window, metres (the run keeps [`loci_core::HISTORY_M`] of history).
pub const MAX_WINDOW_M: f64 = loci_core::HISTORY_M;

/// The `vetting` option of the MSM expert.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct Vetting {
    /// Window, metres travelled, in [0, 200]: an annotation is vetted when the same landmark
    /// was reported in a panorama of the last `window_m` metres (0: vetting off, the default).
    pub window_m: f64,
    /// Factor in [0, 1] on the weight of an annotation that is not vetted (vetted: 1).
    pub unseen_weight: f64,
}

impl Default for Vetting {
    fn default() -> Self {
        Vetting {
            window_m: 0.0,
            unseen_weight: DEFAULT_UNSEEN_WEIGHT,
        }
    }
}

impl Vetting {
    /// Whether vetting is on.
    pub fn is_on(&self) -> bool {
        self.window_m > 0.0
    }

    /// Checks the ranges; the message names the option.
    pub fn validate(&self) -> Result<(), String> {
        if !(0.0..=MAX_WINDOW_M).contains(&self.window_m) {
            return Err(format!(
                "vetting.window_m must be in [0, {MAX_WINDOW_M}], got {}",
                self.window_m
            ));
        }
        if !(0.0..=1.0).contains(&self.unseen_weight) {
            return Err(format!(
                "vetting.unseen_weight must be in [0, 1], got {}",
                self.unseen_weight
            ));
        }
        Ok(())
    }

    /// The weight factor of each of `annotations` given the path's `history` (most recent
    /// first): 1 when vetted, `unseen_weight` otherwise; all 1 when vetting is off.
    pub fn factors(&self, annotations: &[&Annotation], history: &[PastPanorama]) -> Vec<f32> {
        if !self.is_on() {
            return vec![1.0; annotations.len()];
        }
        let window: Vec<&Annotation> = history
            .iter()
            .take_while(|p| p.metres_ago <= self.window_m)
            .flat_map(|p| p.annotations.iter().filter(|a| a.is_near()))
            .collect();
        annotations
            .iter()
            .map(|a| {
                if window.iter().any(|b| same_landmark(a, b)) {
                    1.0
                } else {
                    self.unseen_weight as f32
                }
            })
            .collect()
    }
}

/// Whether two annotations report the same landmark: equal names (ignoring case and spacing)
/// when both are named; otherwise a shared category tag (`amenity=cafe`, …: what a rendered
/// map keeps), since a VLM often reads a name once and not the next time.
pub fn same_landmark(a: &Annotation, b: &Annotation) -> bool {
    let norm = |s: &str| {
        s.split_whitespace()
            .collect::<Vec<_>>()
            .join(" ")
            .to_lowercase()
    };
    match (a.tags.get("name"), b.tags.get("name")) {
        (Some(x), Some(y)) => norm(x) == norm(y),
        _ => a
            .tags
            .iter()
            .any(|(k, v)| is_category_key(k) && b.tags.get(k) == Some(v)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use loci_core::TagBundle;

    fn ann(pairs: &[(&str, &str)]) -> Annotation {
        Annotation::near(TagBundle::pruned(pairs.iter().copied()), None)
    }

    fn past(metres_ago: f64, anns: Vec<Annotation>) -> PastPanorama {
        PastPanorama {
            metres_ago,
            annotations: anns,
        }
    }

    #[test]
    fn a_landmark_seen_three_times_is_kept_and_a_single_sighting_down_weighted() {
        let cafe = ann(&[("amenity", "cafe"), ("name", "Kahvila Sävy")]);
        let made_up = ann(&[("shop", "books"), ("name", "City Market")]);
        // The café was reported 10 m and 20 m back (and is seen now: three sightings); the
        // bookshop only now.
        let history = vec![
            past(
                10.0,
                vec![ann(&[("amenity", "cafe"), ("name", "kahvila  sävy")])],
            ),
            past(20.0, vec![cafe.clone()]),
        ];
        let v = Vetting {
            window_m: 30.0,
            unseen_weight: 0.25,
        };
        assert_eq!(v.factors(&[&cafe, &made_up], &history), vec![1.0, 0.25]);
        // Outside the window the sightings do not count.
        let short = Vetting { window_m: 5.0, ..v };
        assert_eq!(short.factors(&[&cafe], &history), vec![0.25]);
        // Off: every factor 1.
        assert_eq!(
            Vetting::default().factors(&[&cafe, &made_up], &history),
            vec![1.0, 1.0]
        );
        // Far reports in the window vet nothing.
        let far = Annotation::far(cafe.tags.clone(), None, 10.0).unwrap();
        assert_eq!(v.factors(&[&cafe], &[past(10.0, vec![far])]), vec![0.25]);
    }

    #[test]
    fn names_decide_when_both_have_one_and_categories_otherwise() {
        let a = ann(&[("amenity", "cafe"), ("name", "A")]);
        assert!(!same_landmark(
            &a,
            &ann(&[("amenity", "cafe"), ("name", "B")])
        ));
        assert!(same_landmark(&a, &ann(&[("amenity", "cafe")])));
        assert!(!same_landmark(&a, &ann(&[("shop", "bakery")])));
        assert!(same_landmark(
            &ann(&[("name", "Main Street")]),
            &ann(&[("name", "MAIN STREET")])
        ));
    }

    #[test]
    fn out_of_range_options_are_named() {
        let bad = Vetting {
            window_m: 500.0,
            ..Vetting::default()
        };
        assert!(bad.validate().unwrap_err().contains("vetting.window_m"));
        let bad = Vetting {
            unseen_weight: 2.0,
            ..Vetting::default()
        };
        assert!(
            bad.validate()
                .unwrap_err()
                .contains("vetting.unseen_weight")
        );
    }
}
