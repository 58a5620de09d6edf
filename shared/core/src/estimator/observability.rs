//! Observability monitor: how much each error state is being learnt from
//! the measurements, over a sliding window (the paper's problem 6: a state
//! the vehicle's motion does not make observable costs accuracy; testing
//! maneuvers are planned for the ones this monitor flags).
//!
//! Per state `i`, every fusion shrinks the variance from `P⁻ᵢᵢ` to `P⁺ᵢᵢ`;
//! the monitor keeps the exponentially forgotten sum (time constant
//! `window_s`) of the information gained, `ln(P⁻ᵢᵢ / P⁺ᵢᵢ)`, and reports
//! `exp(−sum)`: the product of the posterior/prior variance ratios over the
//! window — 1 for a state no measurement touched (whatever the propagation
//! did), → 0 for one measured well. Combinations of states are learnt
//! together or not at all (heading and a forward accelerometer bias in a
//! steady turn): the monitor also keeps the forgotten sum of the
//! prior-normalised variance reduction `D^{-1/2} (P⁻ − P⁺) D^{-1/2}`
//! (`D = diag P⁻`), whose eigenvectors with the smallest eigenvalues are the
//! directions being learnt least ([`ObservabilityMonitor::least_learnt`]).
//! Pure: time comes with each update.

use std::ops::Range;

use nalgebra::{DMatrix, DVector};

use super::layout::{Block, StateLayout};

/// Default window, s: the paper's 10–50 s bias correlation times.
pub const DEFAULT_WINDOW_S: f64 = 30.0;

/// How much one error-state component was learnt over the window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StateLearning {
    /// The block.
    pub block: Block,
    /// Component within the block.
    pub component: usize,
    /// Product of the posterior/prior variance ratios over the window, in
    /// (0, 1]: 1 = not learnt at all.
    pub variance_ratio: f64,
}

/// A direction of the error state and how much it was learnt.
#[derive(Debug, Clone, PartialEq)]
pub struct Direction {
    /// Prior-normalised variance reduction along it, summed over the window
    /// (0 = nothing learnt; one perfect measurement adds 1).
    pub learnt: f64,
    /// Unit vector over the requested index range, in units of each
    /// state's prior σ.
    pub vector: DVector<f64>,
}

/// The monitor.
#[derive(Debug, Clone)]
pub struct ObservabilityMonitor {
    window_s: f64,
    gain: DVector<f64>,
    reduction: DMatrix<f64>,
    last_us: Option<u64>,
    updates: u64,
}

impl ObservabilityMonitor {
    /// A monitor for an `dim`-state filter with a forgetting time constant
    /// of `window_s` seconds (∞: never forgets).
    pub fn new(dim: usize, window_s: f64) -> Self {
        Self {
            window_s,
            gain: DVector::zeros(dim),
            reduction: DMatrix::zeros(dim, dim),
            last_us: None,
            updates: 0,
        }
    }

    /// Number of updates recorded.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    fn forget_until(&mut self, t_us: u64) {
        let dt = self
            .last_us
            .map_or(0.0, |t| t_us.saturating_sub(t) as f64 * 1e-6);
        self.last_us = Some(self.last_us.map_or(t_us, |t| t.max(t_us)));
        if dt > 0.0 && self.window_s.is_finite() && self.window_s > 0.0 {
            let k = (-dt / self.window_s).exp();
            self.gain *= k;
            self.reduction *= k;
        }
    }

    /// Records one measurement update at `t_us`: the covariance before and
    /// after. Mismatched dimensions and non-finite or non-positive variances
    /// are skipped (false).
    pub fn record_update(&mut self, t_us: u64, prior: &DMatrix<f64>, post: &DMatrix<f64>) -> bool {
        let n = self.gain.len();
        if prior.shape() != (n, n) || post.shape() != (n, n) {
            return false;
        }
        let d = prior.diagonal();
        if !d.iter().all(|v| v.is_finite() && *v > 0.0)
            || !post.as_slice().iter().all(|v| v.is_finite())
        {
            return false;
        }
        self.forget_until(t_us);
        let s = d.map(|v| 1.0 / v.sqrt());
        for i in 0..n {
            let ratio = (post[(i, i)] / prior[(i, i)]).clamp(1e-300, 1.0);
            self.gain[i] -= ratio.ln();
        }
        // Column by column (the storage order).
        let (pr, po, red) = (
            prior.as_slice(),
            post.as_slice(),
            self.reduction.as_mut_slice(),
        );
        for j in 0..n {
            let col = j * n..(j + 1) * n;
            let sj = s[j];
            for (((r, a), b), si) in red[col.clone()]
                .iter_mut()
                .zip(&pr[col.clone()])
                .zip(&po[col])
                .zip(s.iter())
            {
                *r += si * (a - b) * sj;
            }
        }
        self.updates += 1;
        true
    }

    /// Product of the posterior/prior variance ratios of state `i` over the
    /// window as of `t_us` (1 when out of range or never measured).
    pub fn variance_ratio(&self, i: usize, t_us: u64) -> f64 {
        let Some(g) = self.gain.get(i) else {
            return 1.0;
        };
        let dt = self
            .last_us
            .map_or(0.0, |t| t_us.saturating_sub(t) as f64 * 1e-6);
        let k = if self.window_s.is_finite() && self.window_s > 0.0 {
            (-dt / self.window_s).exp()
        } else {
            1.0
        };
        (-g * k).exp()
    }

    /// Every component of `layout`'s blocks with its variance ratio.
    pub fn per_state(&self, layout: &StateLayout, t_us: u64) -> Vec<StateLearning> {
        let mut out = Vec::with_capacity(layout.dim());
        for b in layout.blocks() {
            if let Some(r) = layout.range(b) {
                for (c, i) in r.enumerate() {
                    out.push(StateLearning {
                        block: b,
                        component: c,
                        variance_ratio: self.variance_ratio(i, t_us),
                    });
                }
            }
        }
        out
    }

    /// The `k` directions over the state indices `range` learnt least in
    /// the window (smallest summed normalised reduction first).
    pub fn least_learnt(&self, range: Range<usize>, k: usize) -> Vec<Direction> {
        let n = self.gain.len();
        if range.start >= range.end || range.end > n {
            return Vec::new();
        }
        let m = range.end - range.start;
        let sub = self
            .reduction
            .view((range.start, range.start), (m, m))
            .into_owned();
        let sym = (&sub + sub.transpose()) * 0.5;
        let eig = sym.symmetric_eigen();
        let mut order: Vec<usize> = (0..m).collect();
        order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
        order
            .into_iter()
            .take(k)
            .map(|i| Direction {
                learnt: eig.eigenvalues[i].max(0.0),
                vector: eig.eigenvectors.column(i).into_owned(),
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Kalman update of `p` with a linear measurement `h` of noise variance `r`.
    fn update(p: &DMatrix<f64>, h: &DMatrix<f64>, r: f64) -> DMatrix<f64> {
        let s = h * p * h.transpose() + DMatrix::identity(h.nrows(), h.nrows()) * r;
        let k = p * h.transpose() * s.try_inverse().expect("invertible");
        p - &k * h * p
    }

    /// GIVEN a random constant measured directly k times (prior p₀, noise r)
    /// THEN its ratio is the analytic p_k/p₀ = 1/(1 + k p₀/r), and a state no
    /// measurement touches keeps 1.
    #[test]
    fn a_directly_measured_constant_follows_the_analytic_variance() {
        let (p0, r) = (4.0, 0.5);
        let mut p = DMatrix::from_diagonal(&DVector::from_vec(vec![p0, 2.0]));
        let h = DMatrix::from_row_slice(1, 2, &[1.0, 0.0]);
        let mut m = ObservabilityMonitor::new(2, f64::INFINITY);
        for k in 1..=10u64 {
            let post = update(&p, &h, r);
            assert!(m.record_update(k * 100_000, &p, &post));
            p = post;
            let expect = 1.0 / (1.0 + k as f64 * p0 / r);
            let got = m.variance_ratio(0, k * 100_000);
            assert!((got - expect).abs() < 1e-12, "k {k}: {got} vs {expect}");
            assert!((m.variance_ratio(1, k * 100_000) - 1.0).abs() < 1e-15);
        }
        assert_eq!(m.updates(), 10);
    }

    /// The window forgets with e^{−Δt/W}: one update of ratio ρ seen W
    /// seconds later counts as ρ^{1/e}.
    #[test]
    fn the_window_forgets_exponentially() {
        let p = DMatrix::from_element(1, 1, 1.0);
        let post = DMatrix::from_element(1, 1, 0.25);
        let mut m = ObservabilityMonitor::new(1, 20.0);
        m.record_update(1_000_000, &p, &post);
        let later = m.variance_ratio(0, 21_000_000);
        let expect = 0.25f64.powf((-1.0f64).exp());
        assert!((later - expect).abs() < 1e-12, "{later} vs {expect}");
    }

    /// GIVEN two states of which only the sum is measured THEN the least
    /// learnt direction is their difference (in prior-σ units), with nothing
    /// learnt along it, and the sum is the learnt one.
    #[test]
    fn an_unobservable_combination_is_the_least_learnt_direction() {
        let mut p = DMatrix::from_diagonal(&DVector::from_vec(vec![1.0, 1.0, 9.0]));
        let h = DMatrix::from_row_slice(1, 3, &[1.0, 1.0, 0.0]);
        let mut m = ObservabilityMonitor::new(3, f64::INFINITY);
        for k in 0..20u64 {
            let post = update(&p, &h, 0.1);
            m.record_update(k * 200_000, &p, &post);
            p = post;
        }
        let dirs = m.least_learnt(0..2, 2);
        assert_eq!(dirs.len(), 2);
        let weak = &dirs[0];
        let s = std::f64::consts::FRAC_1_SQRT_2;
        assert!(weak.learnt < 1e-9, "{weak:?}");
        assert!(
            (weak.vector[0] * weak.vector[1] + 0.5).abs() < 1e-9
                && (weak.vector[0].abs() - s).abs() < 1e-9,
            "{weak:?}"
        );
        assert!(dirs[1].learnt > 0.5, "{:?}", dirs[1]);
        // Each component alone still shows learning (their sum is known).
        assert!(m.variance_ratio(0, 4_000_000) < 0.6);
        assert!((m.variance_ratio(2, 4_000_000) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn bad_input_is_skipped() {
        let mut m = ObservabilityMonitor::new(2, 30.0);
        let good = DMatrix::identity(2, 2);
        let mut nan = DMatrix::identity(2, 2);
        nan[(0, 0)] = f64::NAN;
        assert!(!m.record_update(0, &good, &DMatrix::identity(3, 3)));
        assert!(!m.record_update(0, &nan, &good));
        assert!(!m.record_update(0, &good, &nan));
        assert!(!m.record_update(0, &DMatrix::zeros(2, 2), &good));
        assert_eq!(m.updates(), 0);
        assert!(m.least_learnt(1..5, 1).is_empty());
    }
}
