//! Score rows kept across panoramas: an annotation seen before is not scored again.
//!
//! Consecutive panoramas of a path see mostly the same landmarks, and generic annotations
//! (`amenity=bench`, `building=yes`) recur along every path, so the matcher is asked for the
//! same annotation × every-bundle row again and again — at county scale the learned matcher's
//! row is ~10 ms of work. When the matcher promises that a row depends on its annotation alone
//! ([`Matcher::rows_are_independent`]), the expert keeps each row it computed (its non-zero
//! entries) keyed by the annotation's tag bundle and rebuilds the score matrix from kept rows.
//!
//! Invariant: the score matrix handed to the MSM solver is bit for bit the one the matcher
//! would write for the whole batch (the promise, plus zeros written where the row held
//! zeros), so results do not depend on what was kept, on the order panoramas or paths run in,
//! or on threads; the cache only saves time. It is bounded by [`MAX_KEPT_BYTES`], counting
//! each row's entries (8 bytes each), its key's strings and a per-row allowance for the
//! map's entry and the allocations; when full, the least recently used half of the rows is
//! dropped. (Counting entries alone left rows with few entries unbounded: many annotations
//! an extractor makes are new — misspelt names, descriptions — and match few bundles, so a
//! long run or a live localizer would keep their keys without limit.)

use loci_core::{ComponentError, Matcher, TagBundle};
use std::collections::HashMap;
use std::sync::{Arc, Mutex};

/// Bytes kept over all rows, as [`row_bytes`] counts them: 64 MB.
pub const MAX_KEPT_BYTES: usize = 64 << 20;

/// The bytes one kept row is counted as: 8 per entry, its key's strings (and 32 per tag
/// for their headers and allocations), and 128 for the map's entry, the row's allocation
/// and the key's tag list.
fn row_bytes(key: &TagBundle, entries: usize) -> usize {
    let tags: usize = key.iter().map(|(k, v)| k.len() + v.len() + 32).sum();
    entries * std::mem::size_of::<(u32, f32)>() + tags + 128
}

/// One kept row: the (bundle, score) entries that were not 0.
type Row = Arc<[(u32, f32)]>;

#[derive(Default)]
struct Kept {
    rows: HashMap<TagBundle, (Row, u64)>,
    bytes: usize,
    clock: u64,
}

/// The rows of one expert's matcher (see the module docs).
#[derive(Default)]
pub struct RowCache {
    kept: Mutex<Kept>,
    hits: std::sync::atomic::AtomicU64,
    misses: std::sync::atomic::AtomicU64,
}

impl RowCache {
    /// Rows served from the cache and rows the matcher computed, so far.
    pub fn counts(&self) -> (u64, u64) {
        use std::sync::atomic::Ordering::Relaxed;
        (self.hits.load(Relaxed), self.misses.load(Relaxed))
    }

    fn get(&self, a: &TagBundle) -> Option<Row> {
        let mut k = self.kept.lock().ok()?;
        k.clock += 1;
        let now = k.clock;
        let (row, used) = k.rows.get_mut(a)?;
        *used = now;
        Some(row.clone())
    }

    fn put(&self, a: &TagBundle, row: Row) {
        let Ok(mut k) = self.kept.lock() else {
            return;
        };
        let cost = row_bytes(a, row.len());
        if cost > MAX_KEPT_BYTES || k.rows.contains_key(a) {
            return;
        }
        if k.bytes + cost > MAX_KEPT_BYTES {
            // Drop the least recently used half of the rows.
            let mut ages: Vec<u64> = k.rows.values().map(|v| v.1).collect();
            ages.sort_unstable();
            let cut = ages.get(ages.len() / 2).copied().unwrap_or(u64::MAX);
            k.rows.retain(|_, v| v.1 >= cut);
            k.bytes = k
                .rows
                .iter()
                .map(|(key, v)| row_bytes(key, v.0.len()))
                .sum();
        }
        k.clock += 1;
        let now = k.clock;
        k.bytes += cost;
        k.rows.insert(a.clone(), (row, now));
    }

    /// Keeps row `r` of `rows` (`b` wide) as annotation `missing[r]`'s (its non-zero entries).
    fn keep_rows(&self, anns: &[TagBundle], missing: &[usize], rows: &[f32], b: usize) {
        for (r, &i) in missing.iter().enumerate() {
            let row: Row = rows[r * b..(r + 1) * b]
                .iter()
                .enumerate()
                .filter(|(_, s)| **s != 0.0)
                .map(|(j, &s)| (j as u32, s))
                .collect();
            self.put(&anns[i], row);
        }
    }

    /// Fills `scores` (`anns.len() × bundles`, zeroed by the caller) as
    /// `matcher.score_at_least(anns, …)` would: kept rows are copied in, the others are scored
    /// in one call for the missing annotations alone, checked with `validate`, and kept.
    pub fn fill(
        &self,
        matcher: &dyn Matcher,
        anns: &[TagBundle],
        bundles: &[TagBundle],
        threshold: f32,
        scores: &mut [f32],
        validate: impl Fn(&[f32]) -> Result<(), ComponentError>,
    ) -> Result<(), ComponentError> {
        use std::sync::atomic::Ordering::Relaxed;
        let b = bundles.len();
        let kept: Vec<Option<Row>> = anns.iter().map(|a| self.get(a)).collect();
        // The distinct missing annotations, each scored once (a panorama may repeat one).
        let mut missing: Vec<usize> = Vec::new();
        let mut copies: Vec<(usize, usize)> = Vec::new();
        for i in (0..anns.len()).filter(|&i| kept[i].is_none()) {
            match missing.iter().position(|&m| anns[m] == anns[i]) {
                Some(r) => copies.push((i, r)),
                None => missing.push(i),
            }
        }
        self.hits
            .fetch_add((anns.len() - missing.len()) as u64, Relaxed);
        self.misses.fetch_add(missing.len() as u64, Relaxed);
        if missing.len() == anns.len() {
            // Nothing kept and no repeat (the first sight of every annotation): the matcher
            // writes the matrix itself.
            matcher.score_at_least(anns, bundles, threshold, scores)?;
            validate(scores)?;
            self.keep_rows(anns, &missing, scores, b);
        } else if !missing.is_empty() {
            let batch: Vec<TagBundle> = missing.iter().map(|&i| anns[i].clone()).collect();
            let mut fresh = vec![0.0f32; batch.len() * b];
            matcher.score_at_least(&batch, bundles, threshold, &mut fresh)?;
            validate(&fresh)?;
            let rows = missing.iter().enumerate().map(|(r, &i)| (i, r));
            for (i, r) in rows.chain(copies.iter().copied()) {
                scores[i * b..(i + 1) * b].copy_from_slice(&fresh[r * b..(r + 1) * b]);
            }
            self.keep_rows(anns, &missing, &fresh, b);
        }
        for (i, row) in kept.iter().enumerate() {
            if let Some(row) = row {
                let dst = &mut scores[i * b..(i + 1) * b];
                for &(j, s) in row.iter() {
                    // A kept row came from this expert's bundles: every index is < b.
                    if let Some(d) = dst.get_mut(j as usize) {
                        *d = s;
                    }
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn key(i: usize) -> TagBundle {
        TagBundle::pruned([("name", format!("Kahvila {i}")), ("amenity", "cafe".into())])
    }

    #[test]
    fn rows_without_entries_count_against_the_bound() {
        let cache = RowCache::default();
        let empty: Row = Arc::from(Vec::new());
        let per = row_bytes(&key(0), 0);
        let fits = MAX_KEPT_BYTES / per;
        for i in 0..fits + 10 {
            cache.put(&key(i), empty.clone());
            let k = cache.kept.lock().unwrap();
            assert!(
                k.bytes <= MAX_KEPT_BYTES,
                "{} rows, {} bytes",
                k.rows.len(),
                k.bytes
            );
            assert!(k.rows.len() <= fits + 1);
        }
        // The newest rows survived the drop of the least recently used half.
        assert!(cache.get(&key(fits + 9)).is_some());
        assert!(cache.get(&key(0)).is_none());
        let k = cache.kept.lock().unwrap();
        let counted: usize = k.rows.iter().map(|(a, v)| row_bytes(a, v.0.len())).sum();
        assert_eq!(k.bytes, counted);
    }
}
