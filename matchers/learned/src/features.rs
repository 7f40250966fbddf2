//! The classifier's four cross features (docs/method.md, in order): the max and the mean
//! value cosine over keys present in both bundles (0 if none), the cosine of the two `name`
//! values (0 if either lacks one), and house-number compatibility (1 iff both parse as a
//! number or range and overlap; "12A" gives 0).

use crate::encoder::{CachedEncoder, EncoderError, cosine};
use loci_core::TagBundle;
use loci_core::tags::housenumbers_compatible;

/// Number of cross features.
pub const CROSS_FEATURES: usize = 4;

/// The cross features of a pair, values embedded with `enc`.
pub fn cross_features(
    a: &TagBundle,
    b: &TagBundle,
    enc: &CachedEncoder,
) -> Result<[f32; CROSS_FEATURES], EncoderError> {
    let (mut max, mut sum, mut n) = (0.0f32, 0.0f32, 0usize);
    let mut name = 0.0;
    // Both bundles are sorted by key index: merge.
    let (ta, tb) = (a.tags(), b.tags());
    let (mut i, mut j) = (0, 0);
    while i < ta.len() && j < tb.len() {
        match ta[i].key_index.cmp(&tb[j].key_index) {
            std::cmp::Ordering::Less => i += 1,
            std::cmp::Ordering::Greater => j += 1,
            std::cmp::Ordering::Equal => {
                let c = cosine(&enc.get(&ta[i].value)?, &enc.get(&tb[j].value)?);
                max = if n == 0 { c } else { max.max(c) };
                sum += c;
                n += 1;
                if ta[i].key() == "name" {
                    name = c;
                }
                i += 1;
                j += 1;
            }
        }
    }
    let mean = if n > 0 { sum / n as f32 } else { 0.0 };
    let hn = match (a.get("addr:housenumber"), b.get("addr:housenumber")) {
        (Some(x), Some(y)) => f32::from(u8::from(housenumbers_compatible(x, y))),
        _ => 0.0,
    };
    Ok([max, mean, name, hn])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::encoder::HashedNgramEncoder;
    use std::sync::Arc;

    fn b(pairs: &[(&str, &str)]) -> TagBundle {
        TagBundle::pruned(pairs.iter().copied())
    }

    #[test]
    fn hand_made_cases() {
        let enc = CachedEncoder::new(Arc::new(HashedNgramEncoder::new(128)));
        let f = |x: &TagBundle, y: &TagBundle| cross_features(x, y, &enc).unwrap();
        // No shared key: all zero.
        assert_eq!(
            f(&b(&[("amenity", "cafe")]), &b(&[("shop", "kiosk")])),
            [0.0; 4]
        );
        // Same name and category: max = mean = name = 1.
        let v = f(
            &b(&[("amenity", "cafe"), ("name", "Sävy")]),
            &b(&[("amenity", "cafe"), ("name", "Sävy")]),
        );
        assert!(v[..3].iter().all(|x| (x - 1.0).abs() < 1e-5), "{v:?}");
        // Shared key with a different value: the mean is below the max.
        let v = f(
            &b(&[("amenity", "cafe"), ("name", "Sävy")]),
            &b(&[("amenity", "restaurant"), ("name", "Sävy")]),
        );
        assert!((v[0] - 1.0).abs() < 1e-5 && v[1] < v[0] && (v[2] - 1.0).abs() < 1e-5);
        // House numbers: ranges overlap, "12A" never parses.
        let hn = |x: &str, y: &str| {
            f(
                &b(&[("addr:housenumber", x)]),
                &b(&[("addr:housenumber", y)]),
            )[3]
        };
        assert_eq!(hn("665-667", "667"), 1.0);
        assert_eq!(hn("12A", "12A"), 0.0);
        assert_eq!(hn("12", "13"), 0.0);
        // A name on one side only: name feature 0.
        assert_eq!(f(&b(&[("name", "A")]), &b(&[("amenity", "bar")]))[2], 0.0);
    }
}
