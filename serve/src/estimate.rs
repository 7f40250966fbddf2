//! A live estimate: the filter's mean and mode in map metres and lat/lon, the belief's 2 × 2
//! covariance, the mass within 25/50/100 m of the mean, its entropy, and the two flags a
//! robot acts on.
//!
//! - **converged**: at least [`CONVERGED_MASS`] of the belief lies within
//!   [`CONVERGED_RADIUS_M`] of its mean (the paper's EDC₁₀₀ asks the same of the mass around
//!   the truth, which a robot does not know).
//! - **lost** ([`LostTracker`]): each informative observation made while the belief was
//!   converged is scored by how well the belief predicted it against the best any single
//!   cell could: `agreement = log Σ p(c)·L(c) − log max_c L(c)` (≤ 0; nats), with p the belief
//!   before the update and L the observation's likelihood per cell. A belief that agrees with
//!   what is seen sits where L is high (agreement near 0); one the robot was carried away
//!   from (kidnapped) sits where L is low while other cells explain the observation
//!   (agreement near the expert's whole log-likelihood range: −½/σ_l² ≈ −2.29 nats for the
//!   MSM expert at the paper's σ_l). `lost` is true when the mean agreement over the last
//!   [`LOST_WINDOW`] such observations is below −[`LOST_THRESHOLD_NATS`]; the window is
//!   cleared whenever an observation comes while the belief is not converged (an uncertain
//!   belief is not lost) and by a reset.

use loci_core::{Filter, FilterError, LocalFrame};
use serde::Serialize;

/// Share of the belief within [`CONVERGED_RADIUS_M`] of the mean that counts as converged.
pub const CONVERGED_MASS: f64 = 0.5;
/// Radius of the converged test, metres (the paper's largest δ of EDC_δ; the estimate's
/// `mass_within_100_m` is this test's mass).
pub const CONVERGED_RADIUS_M: f64 = 100.0;
const _: () = assert!(CONVERGED_RADIUS_M == 100.0);
/// Informative observations the lost statistic averages.
pub const LOST_WINDOW: usize = 3;
/// The mean agreement (nats) below whose negative the robot is lost: on average the last
/// observations were e ≈ 2.7 times less likely under the belief than at their best cell —
/// for the MSM expert, at least two of three observations contradicting the belief.
pub const LOST_THRESHOLD_NATS: f64 = 1.0;

/// What `estimate` answers (the protocol's `estimate` object).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LiveEstimate {
    /// Always `estimate`.
    #[serde(rename = "type")]
    pub kind: &'static str,
    /// The id of the last observation (`null` before the first).
    pub id: Option<String>,
    /// Probability-weighted mean, map metres (x east, y north).
    pub mean_x_m: f64,
    /// See `mean_x_m`.
    pub mean_y_m: f64,
    /// The mean as WGS84 latitude, degrees.
    pub mean_lat_deg: f64,
    /// The mean as WGS84 longitude, degrees.
    pub mean_lon_deg: f64,
    /// Centre of the most probable cell, map metres.
    pub mode_x_m: f64,
    /// See `mode_x_m`.
    pub mode_y_m: f64,
    /// The mode as latitude, degrees.
    pub mode_lat_deg: f64,
    /// The mode as longitude, degrees.
    pub mode_lon_deg: f64,
    /// Covariance of the belief about its mean, m² (`[[xx, xy], [xy, yy]]`); `null` for a
    /// filter that does not give its belief.
    pub cov_m2: Option<[[f64; 2]; 2]>,
    /// Mass within 25 m of the mean.
    pub mass_within_25_m: f64,
    /// Mass within 50 m of the mean.
    pub mass_within_50_m: f64,
    /// Mass within 100 m of the mean.
    pub mass_within_100_m: f64,
    /// Entropy of the belief over the cells, nats (`ln N` for a uniform one); `null` as
    /// `cov_m2`.
    pub entropy_nats: Option<f64>,
    /// See the module docs.
    pub converged: bool,
    /// See the module docs.
    pub lost: bool,
    /// The lost statistic: the mean agreement of the last informative observations made
    /// while converged, nats (`null` when there are none).
    pub agreement_nats: Option<f64>,
    /// Observations so far (informative or not).
    pub observations: usize,
    /// Messages handled so far in this session, this one included (a restored checkpoint
    /// continues after the message count it holds).
    pub messages: u64,
}

/// The belief's moments: covariance about the mean and entropy, from its log-probabilities.
fn moments(
    filter: &dyn Filter,
    grid: &loci_core::CellGrid,
    mean: loci_core::PointM,
    scratch: &mut Vec<f32>,
) -> Option<([[f64; 2]; 2], f64)> {
    if !filter.log_belief(scratch) || scratch.len() != grid.len() {
        return None;
    }
    let (mut xx, mut xy, mut yy, mut h) = (0.0, 0.0, 0.0, 0.0);
    for (i, &lp) in scratch.iter().enumerate() {
        if lp == f32::NEG_INFINITY {
            continue;
        }
        let p = f64::from(lp).exp();
        let c = grid.centre(i / grid.cols, i % grid.cols) - mean;
        xx += p * c.x * c.x;
        xy += p * c.x * c.y;
        yy += p * c.y * c.y;
        h -= p * f64::from(lp);
    }
    Some(([[xx, xy], [xy, yy]], h))
}

/// Whether `filter`'s belief is converged (see the module docs).
pub fn is_converged(filter: &dyn Filter) -> Result<bool, FilterError> {
    let e = filter.estimate()?;
    Ok(filter.mass_within(e.mean_m, CONVERGED_RADIUS_M)? >= CONVERGED_MASS)
}

/// The estimate of `filter` over `grid` (map frame `frame`); `scratch` is reused.
pub fn estimate(
    filter: &dyn Filter,
    grid: &loci_core::CellGrid,
    frame: &LocalFrame,
    lost: &LostTracker,
    scratch: &mut Vec<f32>,
) -> Result<LiveEstimate, FilterError> {
    let e = filter.estimate()?;
    let (mean, mode) = (frame.to_geo(e.mean_m), frame.to_geo(e.mode_m));
    let within = |r: f64| filter.mass_within(e.mean_m, r);
    let (m25, m50, m100) = (within(25.0)?, within(50.0)?, within(100.0)?);
    let moments = moments(filter, grid, e.mean_m, scratch);
    // CONVERGED_RADIUS_M is 100 m: the mass just measured.
    let converged = m100 >= CONVERGED_MASS;
    Ok(LiveEstimate {
        kind: "estimate",
        id: None,
        mean_x_m: e.mean_m.x,
        mean_y_m: e.mean_m.y,
        mean_lat_deg: mean.lat_deg,
        mean_lon_deg: mean.lon_deg,
        mode_x_m: e.mode_m.x,
        mode_y_m: e.mode_m.y,
        mode_lat_deg: mode.lat_deg,
        mode_lon_deg: mode.lon_deg,
        cov_m2: moments.map(|m| m.0),
        mass_within_25_m: m25,
        mass_within_50_m: m50,
        mass_within_100_m: m100,
        entropy_nats: moments.map(|m| m.1),
        converged,
        lost: lost.lost(),
        agreement_nats: lost.mean(),
        observations: 0,
        messages: 0,
    })
}

/// The lost statistic over the last informative observations (see the module docs).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LostTracker {
    /// The last [`LOST_WINDOW`] log Bayes factors, oldest first.
    pub factors_nats: Vec<f64>,
}

impl LostTracker {
    /// Adds the agreement of one informative observation: `log_belief` is the belief before
    /// the update (log-probabilities per cell), `cell_ll` the observation's log-likelihood
    /// per cell, `converged` whether the belief was converged before it (when not, the
    /// window is cleared instead). Non-finite inputs add nothing.
    pub fn add(&mut self, log_belief: &[f32], cell_ll: &[f32], converged: bool) {
        if !converged {
            self.factors_nats.clear();
            return;
        }
        if log_belief.len() != cell_ll.len() || cell_ll.is_empty() {
            return;
        }
        let top = cell_ll.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        if !top.is_finite() {
            return;
        }
        let mut under_belief = 0.0f64;
        for (&lp, &ll) in log_belief.iter().zip(cell_ll) {
            if lp > f32::NEG_INFINITY && ll > f32::NEG_INFINITY {
                under_belief += f64::from(lp).exp() * f64::from(ll - top).exp();
            }
        }
        let factor = under_belief.max(f64::MIN_POSITIVE).ln();
        if factor.is_finite() {
            self.factors_nats.push(factor);
            if self.factors_nats.len() > LOST_WINDOW {
                self.factors_nats.remove(0);
            }
        }
    }

    /// The mean factor of the window, when it has any.
    pub fn mean(&self) -> Option<f64> {
        (!self.factors_nats.is_empty())
            .then(|| self.factors_nats.iter().sum::<f64>() / self.factors_nats.len() as f64)
    }

    /// Whether the window is full and its mean below −[`LOST_THRESHOLD_NATS`].
    pub fn lost(&self) -> bool {
        self.factors_nats.len() == LOST_WINDOW
            && self.mean().is_some_and(|m| m < -LOST_THRESHOLD_NATS)
    }

    /// Forgets every factor (after a reset).
    pub fn clear(&mut self) {
        self.factors_nats.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn agreement_is_near_zero_when_the_belief_predicts_and_negative_when_it_contradicts() {
        // Four cells; the observation says cell 0.
        let ll = [0.0f32, -3.0, -3.0, -3.0];
        let at_0 = [
            0.0f32,
            f32::NEG_INFINITY,
            f32::NEG_INFINITY,
            f32::NEG_INFINITY,
        ];
        let at_3 = [
            f32::NEG_INFINITY,
            f32::NEG_INFINITY,
            f32::NEG_INFINITY,
            0.0f32,
        ];
        let mut t = LostTracker::default();
        t.add(&at_0, &ll, true);
        assert!(t.mean().unwrap().abs() < 1e-9);
        let mut t = LostTracker::default();
        for _ in 0..LOST_WINDOW {
            assert!(!t.lost());
            t.add(&at_3, &ll, true);
        }
        assert!(t.lost() && (t.mean().unwrap() + 3.0).abs() < 1e-6, "{t:?}");
        // An unconverged belief is not lost: the window is cleared.
        t.add(&at_3, &ll, false);
        assert!(!t.lost() && t.mean().is_none());
    }
}
