//! The odometry noise model shared by the paths (which inject the noise) and the filters
//! (whose motion update blurs by the same σ).
//!
//! Odometry between consecutive poses is the true displacement plus independent N(0, σ²·d)
//! noise per axis, d the distance travelled in metres: σ = σ_n·√d.

/// σ_n of the odometry noise and of the filters' motion blur, m/√m (paper §Path Experiment
/// Setup: 0.141 m/√m, "1 m error standard deviation for 50 m of travel"; the reference code
/// defaults to 0.05).
pub const DEFAULT_SIGMA_N_M_PER_SQRT_M: f64 = 0.141;

/// The initial belief of a filter (every filter takes the same two; the paper starts from
/// the uniform one).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Prior {
    /// Uniform over the filter's grid (the paper's setting).
    Uniform,
    /// Isotropic Gaussian around `centre_m` with standard deviation `sigma_m` (tracking
    /// studies).
    Gaussian {
        /// Mean, metres in the map frame.
        centre_m: crate::PointM,
        /// Standard deviation, metres.
        sigma_m: f64,
    },
}
