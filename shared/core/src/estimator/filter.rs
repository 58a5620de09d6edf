//! The error-state filter: mean and covariance, propagated either through the
//! exact nonlinear error equations with cubature sigma points or through the
//! linearised transition matrix, and updated by any measurement model.
//!
//! Sigma points: the third-degree spherical-radial cubature rule (a UKF with
//! κ = 0): `2n` points at `x̄ ± √n · col_i(√P)`, equal positive weights
//! `1/(2n)`. Positive weights keep the covariance positive semi-definite
//! however nonlinear the model; the points reach √n σ, so large attitude
//! errors are sampled where the full rotation `ΔA(Δλ)` departs from
//! `I + [φ×]`.

use nalgebra::{DMatrix, DVector};
use thiserror::Error;

use super::config::FilterKind;
use super::error_dynamics::{propagate_nonlinear, transition_matrix, BiasDecay, Segment};
use super::layout::{Block, StateLayout};

/// Numerical trouble in the filter; the estimator reacts by repairing or
/// resetting the covariance and counting the event.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum FilterError {
    /// The covariance lost positive definiteness and could not be repaired.
    #[error("covariance is not positive definite")]
    NotPositiveDefinite,
    /// The innovation covariance could not be inverted.
    #[error("innovation covariance is singular")]
    SingularInnovation,
    /// A NaN or infinity appeared.
    #[error("non-finite value in the filter")]
    NonFinite,
}

/// Result of fusing one measurement vector.
#[derive(Debug, Clone, PartialEq)]
pub struct UpdateOutcome {
    /// Innovation `z − h(x̂)` (measurement units).
    pub innovation: DVector<f64>,
    /// Innovation variances (diagonal of `S`).
    pub innovation_var: DVector<f64>,
    /// Normalised innovation squared `νᵀ S⁻¹ ν`.
    pub nis: f64,
}

/// The rows of a transition matrix `F` that differ from the identity, each
/// as its non-zero `(column, value)` entries. The error dynamics' `F` is
/// mostly identity (constant states) and the rest is sparse (a velocity row
/// reads attitude, velocity, position and its own sensor errors; a decaying
/// state reads only itself), so products with `F` cost `O(nnz · n)`.
pub fn non_identity_rows(f: &DMatrix<f64>) -> Vec<(usize, Vec<(usize, f64)>)> {
    let n = f.nrows();
    let mut rows = Vec::with_capacity(n);
    let mut entries = Vec::with_capacity(n);
    for i in 0..n {
        entries.clear();
        entries.extend((0..n).filter(|&j| f[(i, j)] != 0.0).map(|j| (j, f[(i, j)])));
        if entries[..] != [(i, 1.0)] {
            rows.push((i, entries.clone()));
        }
    }
    rows
}

/// `X Fᵀ` for `F` given by its non-identity rows: column `i` of the result
/// is `Σₖ fᵢₖ X[:, k]` for those rows, `X[:, i]` for the identity rows.
fn times_transpose(x: &DMatrix<f64>, rows: &[(usize, Vec<(usize, f64)>)]) -> DMatrix<f64> {
    let mut out = x.clone();
    for (i, entries) in rows {
        let mut col = out.column_mut(*i);
        col.fill(0.0);
        for &(k, v) in entries {
            col.axpy(v, &x.column(k), 1.0);
        }
    }
    out
}

/// `F P Fᵀ` for a symmetric `P` and a transition matrix that is the
/// identity outside a few sparse rows (attitude, velocity, position,
/// decaying states), touching only the non-zero entries of those rows:
/// `O(nnz · n)` instead of `O(n³)` (see [`sandwich_rows`]).
pub fn sandwich(f: &DMatrix<f64>, p: &DMatrix<f64>) -> DMatrix<f64> {
    sandwich_rows(&non_identity_rows(f), p)
}

/// [`sandwich`] for `F` given by its [`non_identity_rows`] (the set `D`).
/// `B = P Fᵀ` changes only `P`'s columns in `D`; `C = F B` equals `B` in
/// the rows outside `D`, and by symmetry `C[i, j] = B[j, i]` for `i ∈ D`,
/// `j ∉ D`; only the `D × D` block needs `F` again.
fn sandwich_rows(rows: &[(usize, Vec<(usize, f64)>)], p: &DMatrix<f64>) -> DMatrix<f64> {
    let n = p.nrows();
    let b = times_transpose(p, rows);
    let mut c = b.clone();
    let mut dense = vec![false; n];
    for (i, _) in rows {
        dense[*i] = true;
    }
    let (bs, cs) = (b.as_slice(), c.as_mut_slice());
    for (i, entries) in rows {
        let b_col_i = &bs[i * n..(i + 1) * n];
        for (j, &v) in b_col_i.iter().enumerate() {
            if !dense[j] {
                cs[j * n + i] = v;
            }
        }
        for (j, _) in rows {
            let b_col_j = &bs[j * n..(j + 1) * n];
            cs[j * n + i] = entries.iter().map(|&(k, v)| v * b_col_j[k]).sum();
        }
    }
    c
}

/// The first three columns of the lower Cholesky factor of `p` (`n × 3`),
/// computed from `p`'s first three columns alone: `L₁₁ = chol(P₁₁)`,
/// `L₂₁ = P₂₁ L₁₁⁻ᵀ`, `O(n)` instead of the full factor's `O(n³)`. `None`
/// when `P₁₁` is not positive definite.
pub fn leading_cholesky_columns(p: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let n = p.nrows();
    if n < 3 {
        return None;
    }
    let l11 = p.fixed_view::<3, 3>(0, 0).into_owned().cholesky()?.l();
    let l11_inv_t = l11.try_inverse()?.transpose();
    let mut out = DMatrix::zeros(n, 3);
    out.fixed_view_mut::<3, 3>(0, 0).copy_from(&l11);
    for i in 3..n {
        let row = p.fixed_view::<1, 3>(i, 0) * l11_inv_t;
        out.fixed_view_mut::<1, 3>(i, 0).copy_from(&row);
    }
    Some(out)
}

/// Predicted residual mean, its covariance without noise, and the
/// state–measurement cross-covariance.
type PredictedMeasurement = (DVector<f64>, DMatrix<f64>, DMatrix<f64>);

/// A measurement predicted from the error state (see [`ErrorFilter::predict`]).
#[derive(Debug, Clone)]
pub struct Prediction {
    /// Predicted residual mean.
    pub zbar: DVector<f64>,
    /// Its covariance, without measurement noise.
    pub pzz: DMatrix<f64>,
    /// State–measurement cross-covariance.
    pub pxz: DMatrix<f64>,
    /// Jacobian at the prior (linear filter only).
    pub h: Option<DMatrix<f64>>,
}

impl Prediction {
    /// Innovation `y − z̄` and its covariance `Pzz + R`.
    pub fn innovation(&self, y: &DVector<f64>, r: &DVector<f64>) -> (DVector<f64>, DMatrix<f64>) {
        let mut s = self.pzz.clone();
        for i in 0..r.len() {
            s[(i, i)] += r[i];
        }
        (y - &self.zbar, s)
    }
}

/// Mean and covariance of the error state.
#[derive(Debug, Clone)]
pub struct ErrorFilter {
    kind: FilterKind,
    layout: StateLayout,
    /// Error-state mean.
    pub x: DVector<f64>,
    /// Error-state covariance.
    pub p: DMatrix<f64>,
    /// Covariance repairs done so far.
    pub repairs: u64,
    /// Calls of [`Self::leading_cholesky_columns`] so far.
    leading_calls: u64,
}

/// Every this many six-point rules the whole covariance is factorised (its
/// positive definiteness checked, repaired if lost): 8 calls are 1–2 s of
/// data at the default propagation interval.
const FULL_CHECK_EVERY: u64 = 8;

/// A measurement model for the filter: `h(x)` predicts the measurement
/// *residual* `z − ẑ(nominal)` caused by the error state `x`.
pub trait MeasurementModel {
    /// Dimension of the measurement.
    fn dim(&self) -> usize;
    /// Nonlinear prediction of the residual for error state `x`.
    fn predict(&self, x: &DVector<f64>) -> DVector<f64>;
    /// Jacobian `∂h/∂x` at `x` (used by the linear filter).
    fn jacobian(&self, x: &DVector<f64>) -> DMatrix<f64>;
}

impl ErrorFilter {
    /// A filter with zero mean and covariance `p0`.
    pub fn new(kind: FilterKind, layout: StateLayout, p0: DMatrix<f64>) -> Self {
        let n = layout.dim();
        Self {
            kind,
            layout,
            x: DVector::zeros(n),
            p: p0,
            repairs: 0,
            leading_calls: 0,
        }
    }

    /// The state layout.
    pub fn layout(&self) -> &StateLayout {
        &self.layout
    }

    /// Which filter this is.
    pub fn kind(&self) -> FilterKind {
        self.kind
    }

    /// Cubature points of `(x, P)`.
    fn sigma_points(&mut self) -> Result<Vec<DVector<f64>>, FilterError> {
        let n = self.layout.dim();
        let l = self.cholesky()?;
        let s = (n as f64).sqrt();
        let mut pts = Vec::with_capacity(2 * n);
        for i in 0..n {
            let d = l.column(i) * s;
            pts.push(&self.x + &d);
            pts.push(&self.x - &d);
        }
        Ok(pts)
    }

    /// The first three columns of `P`'s lower Cholesky factor (all the
    /// six-point rules use). Every [`FULL_CHECK_EVERY`]-th call, and
    /// whenever the leading block is not positive definite, the whole of `P`
    /// is factorised instead (and repaired once if needed): positive
    /// definiteness is checked on the full matrix at that rate, not only on
    /// its attitude block.
    fn leading_cholesky_columns(&mut self) -> Result<DMatrix<f64>, FilterError> {
        self.leading_calls = self.leading_calls.wrapping_add(1);
        if self.leading_calls % FULL_CHECK_EVERY != 0 {
            if let Some(l) = leading_cholesky_columns(&self.p) {
                return Ok(l);
            }
        }
        Ok(self.cholesky()?.columns(0, 3).into_owned())
    }

    /// Lower Cholesky factor of `P`, repairing `P` once if needed.
    fn cholesky(&mut self) -> Result<DMatrix<f64>, FilterError> {
        if let Some(c) = self.p.clone().cholesky() {
            return Ok(c.l());
        }
        self.repair();
        self.p
            .clone()
            .cholesky()
            .map(|c| c.l())
            .ok_or(FilterError::NotPositiveDefinite)
    }

    /// Forces `P` symmetric positive definite: symmetrise, then clamp
    /// eigenvalues to a small positive floor.
    pub fn repair(&mut self) {
        self.repairs += 1;
        let sym = (&self.p + self.p.transpose()) * 0.5;
        let eig = sym.symmetric_eigen();
        let floor = 1e-18_f64.max(eig.eigenvalues.amax() * 1e-15);
        let vals = eig.eigenvalues.map(|v| v.max(floor));
        self.p = &eig.eigenvectors * DMatrix::from_diagonal(&vals) * eig.eigenvectors.transpose();
    }

    /// True when every entry of the mean and the covariance is finite.
    fn is_finite(&self) -> bool {
        let finite = |s: &[f64]| s.iter().all(|v| v.is_finite());
        finite(self.x.as_slice()) && finite(self.p.as_slice())
    }

    fn symmetrise(&mut self) {
        let n = self.p.nrows();
        for i in 0..n {
            for j in 0..i {
                let m = 0.5 * (self.p[(i, j)] + self.p[(j, i)]);
                self.p[(i, j)] = m;
                self.p[(j, i)] = m;
            }
        }
    }

    /// Propagates mean and covariance over `seg`, adding discrete process
    /// noise `q` (diagonal, per state).
    pub fn propagate(
        &mut self,
        seg: &Segment,
        decay: BiasDecay,
        q: &DVector<f64>,
    ) -> Result<(), FilterError> {
        match self.kind {
            FilterKind::LinearEkf => {
                let f = transition_matrix(&self.layout, seg, decay);
                self.x = &f * &self.x;
                self.p = sandwich(&f, &self.p);
            }
            FilterKind::Nonlinear if self.attitude_subspace_exact() => {
                self.propagate_fast(seg, decay)?
            }
            FilterKind::Nonlinear => self.propagate_full(seg, decay)?,
        }
        for i in 0..q.len() {
            self.p[(i, i)] += q[i];
        }
        self.symmetrise();
        if self.is_finite() {
            Ok(())
        } else {
            Err(FilterError::NonFinite)
        }
    }

    /// True when the mean is zero outside the GPS-error block (closed loop,
    /// after every feedback). Then the Cholesky columns past the attitude
    /// carry no attitude spread, the models are linear along them, and only
    /// the six attitude points need the nonlinear model: the cubature result
    /// is reproduced exactly at a fraction of the cost (see `propagate_fast`).
    pub fn attitude_subspace_exact(&self) -> bool {
        let keep = self.layout.range(Block::GpsPosBias);
        self.x
            .iter()
            .enumerate()
            .all(|(i, v)| *v == 0.0 || keep.as_ref().is_some_and(|r| r.contains(&i)))
    }

    /// The full cubature propagation: all `2n` points through the model.
    fn propagate_full(&mut self, seg: &Segment, decay: BiasDecay) -> Result<(), FilterError> {
        let pts = self.sigma_points()?;
        let w = 1.0 / pts.len() as f64;
        let prop: Vec<DVector<f64>> = pts
            .iter()
            .map(|p| propagate_nonlinear(&self.layout, seg, decay, p))
            .collect();
        let n = self.layout.dim();
        let mut mean = DVector::zeros(n);
        for p in &prop {
            mean += p;
        }
        mean *= w;
        let mut dev = DMatrix::zeros(n, prop.len());
        for (k, p) in prop.iter().enumerate() {
            dev.set_column(k, &(p - &mean));
        }
        self.p = &dev * dev.transpose() * w;
        self.x = mean;
        Ok(())
    }

    /// The same cubature propagation, evaluating the nonlinear model only at
    /// the six points spread along the first three Cholesky columns (the
    /// only ones with an attitude component, `L` being lower triangular).
    /// Along every other column the attitude stays at the mean (zero) and
    /// the error equations are linear (`F`, the exact Jacobian there), so
    /// those `2(n − 3)` points contribute `F (P − L₃L₃ᵀ) Fᵀ` in closed form.
    /// (Exact up to the curvature of the error equations along the sensor
    /// error directions — second order in sensor error × interval, µrad;
    /// checked against the full rule in the tests.)
    fn propagate_fast(&mut self, seg: &Segment, decay: BiasDecay) -> Result<(), FilterError> {
        let n = self.layout.dim();
        let l = self.leading_cholesky_columns()?;
        let s = (n as f64).sqrt();
        let f = transition_matrix(&self.layout, seg, decay);
        let fx = &f * &self.x;
        let w = 1.0 / (2 * n) as f64;
        let mut pts = Vec::with_capacity(6);
        for i in 0..3 {
            let d = l.column(i) * s;
            pts.push(propagate_nonlinear(
                &self.layout,
                seg,
                decay,
                &(&self.x + &d),
            ));
            pts.push(propagate_nonlinear(
                &self.layout,
                seg,
                decay,
                &(&self.x - &d),
            ));
        }
        let mut mean = fx.clone();
        for p in &pts {
            mean += (p - &fx) * w;
        }
        let c = &fx - &mean;
        // F (P − L₃L₃ᵀ) Fᵀ + Σ wᵢ dᵢdᵢᵀ as F P Fᵀ plus one rank-10 product
        // A Bᵀ: A = [F L₃ | √w dᵢ], B = [−F L₃ | √w dᵢ].
        let rows = non_identity_rows(&f);
        let mut p_new = sandwich_rows(&rows, &self.p);
        let fl = times_transpose(&l.transpose(), &rows).transpose();
        let mut a = DMatrix::zeros(n, 3 + 1 + pts.len());
        let mut b = DMatrix::zeros(n, 3 + 1 + pts.len());
        a.columns_mut(0, 3).copy_from(&fl);
        b.columns_mut(0, 3).copy_from(&(-fl));
        let wc = (2.0 * (n - 3) as f64 * w).sqrt();
        a.column_mut(3).copy_from(&(&c * wc));
        b.column_mut(3).copy_from(&(&c * wc));
        for (k, p) in pts.iter().enumerate() {
            let d = (p - &mean) * w.sqrt();
            a.column_mut(4 + k).copy_from(&d);
            b.column_mut(4 + k).copy_from(&d);
        }
        p_new.gemm(1.0, &a, &b.transpose(), 1.0);
        self.p = p_new;
        self.x = mean;
        Ok(())
    }

    /// Innovation statistics for a measurement without fusing it: predicted
    /// residual mean, its covariance (without `r`) and the state–measurement
    /// cross-covariance.
    fn predict_measurement(
        &mut self,
        model: &dyn MeasurementModel,
    ) -> Result<PredictedMeasurement, FilterError> {
        match self.kind {
            FilterKind::LinearEkf => {
                let h = model.jacobian(&self.x);
                let zhat = model.predict(&self.x);
                let pht = &self.p * h.transpose();
                let hph = &h * &pht;
                Ok((zhat, hph, pht))
            }
            FilterKind::Nonlinear if self.attitude_subspace_exact() => self.predict_fast(model),
            FilterKind::Nonlinear => self.predict_full(model),
        }
    }

    /// Measurement prediction through all `2n` cubature points.
    fn predict_full(
        &mut self,
        model: &dyn MeasurementModel,
    ) -> Result<PredictedMeasurement, FilterError> {
        let pts = self.sigma_points()?;
        let w = 1.0 / pts.len() as f64;
        let zs: Vec<DVector<f64>> = pts.iter().map(|p| model.predict(p)).collect();
        let m = model.dim();
        let n = self.layout.dim();
        let mut zbar = DVector::zeros(m);
        for z in &zs {
            zbar += z;
        }
        zbar *= w;
        let mut dz = DMatrix::zeros(m, zs.len());
        let mut dx = DMatrix::zeros(n, zs.len());
        for (k, (z, p)) in zs.iter().zip(pts.iter()).enumerate() {
            dz.set_column(k, &(z - &zbar));
            dx.set_column(k, &(p - &self.x));
        }
        let pzz = &dz * dz.transpose() * w;
        let pxz = &dx * dz.transpose() * w;
        Ok((zbar, pzz, pxz))
    }

    /// The same prediction with the model evaluated at the six attitude
    /// points only; along the other Cholesky columns the model is linear
    /// (its Jacobian `H` at the mean), as in [`Self::propagate_fast`].
    fn predict_fast(
        &mut self,
        model: &dyn MeasurementModel,
    ) -> Result<PredictedMeasurement, FilterError> {
        let n = self.layout.dim();
        let l = self.leading_cholesky_columns()?;
        let s = (n as f64).sqrt();
        let h = model.jacobian(&self.x);
        let hx = model.predict(&self.x);
        let w = 1.0 / (2 * n) as f64;
        let mut pts = Vec::with_capacity(6);
        for i in 0..3 {
            let d = l.column(i) * s;
            let xp = &self.x + &d;
            let xm = &self.x - &d;
            pts.push((d.clone(), model.predict(&xp)));
            pts.push((-d, model.predict(&xm)));
        }
        let mut zbar = hx.clone();
        for (_, z) in &pts {
            zbar += (z - &hx) * w;
        }
        let c = &hx - &zbar;
        // (P − L₃L₃ᵀ) Hᵀ without forming the n × n difference.
        let ht = h.transpose();
        let mut pht = &self.p * &ht;
        pht.gemm(-1.0, &l, &(l.transpose() * &ht), 1.0);
        let mut pzz = &h * &pht;
        pzz += &c * c.transpose() * (2.0 * (n - 3) as f64 * w);
        let mut pxz = pht;
        for (dx, z) in &pts {
            let dz = z - &zbar;
            pzz += &dz * dz.transpose() * w;
            pxz += dx * dz.transpose() * w;
        }
        Ok((zbar, pzz, pxz))
    }

    /// Predicts a measurement once: the residual mean, its covariance
    /// without noise, the cross-covariance and (linear filter) the Jacobian
    /// at the prior. Gating and fusing a subset of rows reuse it.
    pub fn predict(&mut self, model: &dyn MeasurementModel) -> Result<Prediction, FilterError> {
        let (zbar, pzz, pxz) = self.predict_measurement(model)?;
        let h = match self.kind {
            FilterKind::LinearEkf => Some(model.jacobian(&self.x)),
            FilterKind::Nonlinear => None,
        };
        Ok(Prediction { zbar, pzz, pxz, h })
    }

    /// Innovation and its covariance `S = Pzz + R` for a residual `y`
    /// (measurement − nominal prediction) without fusing.
    pub fn innovation(
        &mut self,
        model: &dyn MeasurementModel,
        y: &DVector<f64>,
        r: &DVector<f64>,
    ) -> Result<(DVector<f64>, DMatrix<f64>), FilterError> {
        let pred = self.predict(model)?;
        Ok(pred.innovation(y, r))
    }

    /// Fuses residual `y` with noise variances `r` through `model`.
    pub fn update(
        &mut self,
        model: &dyn MeasurementModel,
        y: &DVector<f64>,
        r: &DVector<f64>,
    ) -> Result<UpdateOutcome, FilterError> {
        let pred = self.predict(model)?;
        let rows: Vec<usize> = (0..y.len()).collect();
        self.update_rows(&pred, &rows, y, r)
    }

    /// Fuses the rows `rows` of a prediction with residuals `y` and noise
    /// variances `r` (both already restricted to those rows).
    pub fn update_rows(
        &mut self,
        pred: &Prediction,
        rows: &[usize],
        y: &DVector<f64>,
        r: &DVector<f64>,
    ) -> Result<UpdateOutcome, FilterError> {
        let m = rows.len();
        let zbar = DVector::from_iterator(m, rows.iter().map(|&i| pred.zbar[i]));
        let mut s = DMatrix::from_fn(m, m, |a, b| pred.pzz[(rows[a], rows[b])]);
        for i in 0..m {
            s[(i, i)] += r[i];
        }
        let pxz = DMatrix::from_fn(self.layout.dim(), m, |a, b| pred.pxz[(a, rows[b])]);
        let nu = y - zbar;
        let chol = s
            .clone()
            .cholesky()
            .ok_or(FilterError::SingularInnovation)?;
        let s_inv_nu = chol.solve(&nu);
        let nis = nu.dot(&s_inv_nu);
        // K = Pxz S⁻¹ ;  x += K ν ;  P −= K S Kᵀ = K Pxzᵀ
        let kt = chol.solve(&pxz.transpose());
        self.x += kt.transpose() * &nu;
        match &pred.h {
            Some(h_all) => {
                // Joseph form for the linear filter, with H at the prior:
                // P = (I − KH) P (I − KH)ᵀ + K R Kᵀ.
                let h = DMatrix::from_fn(m, self.layout.dim(), |a, b| h_all[(rows[a], b)]);
                let k = kt.transpose();
                let n = self.layout.dim();
                let ikh = DMatrix::identity(n, n) - &k * &h;
                self.p = &ikh * &self.p * ikh.transpose()
                    + &k * DMatrix::from_diagonal(r) * k.transpose();
            }
            None => {
                self.p.gemm(-1.0, &kt.transpose(), &pxz.transpose(), 1.0);
            }
        }
        self.symmetrise();
        if !self.p.diagonal().iter().all(|v| *v > 0.0) {
            self.repair();
        }
        if !self.is_finite() {
            return Err(FilterError::NonFinite);
        }
        Ok(UpdateOutcome {
            innovation: nu,
            innovation_var: s.diagonal(),
            nis,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimator::layout::StateSelection;

    struct Linear {
        h: DMatrix<f64>,
    }
    impl MeasurementModel for Linear {
        fn dim(&self) -> usize {
            self.h.nrows()
        }
        fn predict(&self, x: &DVector<f64>) -> DVector<f64> {
            &self.h * x
        }
        fn jacobian(&self, _x: &DVector<f64>) -> DMatrix<f64> {
            self.h.clone()
        }
    }

    #[test]
    fn both_filters_agree_on_a_linear_measurement() {
        let layout = StateLayout::new(&StateSelection::core_only());
        let mut p0 = DMatrix::identity(15, 15);
        for i in 0..15 {
            p0[(i, i)] = 0.1 + 0.01 * i as f64;
        }
        let mut h = DMatrix::zeros(3, 15);
        for i in 0..3 {
            h[(i, 6 + i)] = 1.0;
        }
        let model = Linear { h };
        let y = DVector::from_vec(vec![0.3, -0.2, 0.1]);
        let r = DVector::from_vec(vec![0.04, 0.04, 0.09]);
        let mut a = ErrorFilter::new(FilterKind::LinearEkf, layout.clone(), p0.clone());
        let mut b = ErrorFilter::new(FilterKind::Nonlinear, layout, p0);
        let oa = a.update(&model, &y, &r).expect("update");
        let ob = b.update(&model, &y, &r).expect("update");
        assert!((&a.x - &b.x).amax() < 1e-12);
        assert!((&a.p - &b.p).amax() < 1e-12);
        assert!((oa.nis - ob.nis).abs() < 1e-12);
        // Scalar check against the textbook KF on the first position axis.
        let k = 0.16 / (0.16 + 0.04);
        assert!((a.x[6] - k * 0.3).abs() < 1e-12);
        assert!((a.p[(6, 6)] - (1.0 - k) * 0.16).abs() < 1e-12);
    }

    #[test]
    fn attitude_subspace_shortcut_reproduces_the_full_cubature() {
        use crate::attitude::quat_from_euler;
        use crate::estimator::gps::{GpsModel, GpsParts, NominalAt};
        use crate::estimator::layout::StateSelection;
        use nalgebra::Vector3;
        let layout = StateLayout::new(&StateSelection {
            scale_factors: true,
            misalignment: true,
            lever_arm: true,
            latencies: true,
            gps_bias: true,
            bias_rates: true,
            in_run_bias: true,
        });
        let n = layout.dim();
        // A dense covariance with large attitude uncertainty (20°).
        let mut a = DMatrix::<f64>::zeros(n, n);
        for i in 0..n {
            for j in 0..n {
                a[(i, j)] = (((i * 31 + j * 17) % 23) as f64 / 23.0 - 0.5) * 0.1;
            }
            a[(i, i)] += 1.0;
        }
        // Correlations from a·aᵀ, standard deviations of realistic size:
        // attitude 20°, gyro bias 0.5 °/s, scale 1 %, misalignment 1°, …
        let c = &a * a.transpose();
        let sd: Vec<f64> = layout
            .blocks()
            .flat_map(|b| {
                let v = match b {
                    Block::Attitude => 20f64.to_radians(),
                    Block::Velocity => 1.0,
                    Block::Position => 3.0,
                    Block::GyroBias => 0.5f64.to_radians(),
                    Block::AccelBias => 0.3,
                    Block::GyroBiasRate => 1.5e-5,
                    Block::AccelBiasRate => 2e-4,
                    Block::GyroBiasInRun => 2e-4,
                    Block::AccelBiasInRun => 6e-3,
                    Block::GyroScale | Block::AccelScale => 0.01,
                    Block::GyroMisalignment | Block::AccelMisalignment => 1f64.to_radians(),
                    Block::LeverArm => 0.1,
                    Block::GpsPosLatency | Block::GpsVelLatency => 0.1,
                    Block::GpsPosBias => 1.0,
                };
                std::iter::repeat_n(v, b.dim())
            })
            .collect();
        let p0 = DMatrix::from_fn(n, n, |i, j| {
            c[(i, j)] / (c[(i, i)] * c[(j, j)]).sqrt() * sd[i] * sd[j]
        });
        let mut seg = Segment::default();
        for k in 0..10 {
            let c = quat_from_euler(0.1, 0.05, 0.3 * k as f64)
                .to_rotation_matrix()
                .into_inner();
            seg.add_step(
                &c,
                &Vector3::new(0.002, -0.001, 0.01),
                &Vector3::new(0.2, 0.3, -0.98),
                0.01,
                &Vector3::new(5e-5, 0.0, -5e-5),
                &Vector3::new(1e-4, 0.0, -1e-4),
                3e-6,
                true,
            );
        }
        let decay = BiasDecay {
            gyro: 1.0,
            accel: 1.0,
            gps: 0.99,
            gyro_in_run: 0.98,
            accel_in_run: 0.97,
        };
        let mut fast = ErrorFilter::new(FilterKind::Nonlinear, layout.clone(), p0.clone());
        let mut full = fast.clone();
        fast.propagate_fast(&seg, decay).expect("fast");
        full.propagate_full(&seg, decay).expect("full");
        let scale = full.p.amax();
        println!(
            "propagation: |ΔP| / max P = {:.2e}, |Δx| = {:.2e}",
            (&fast.p - &full.p).amax() / scale,
            (&fast.x - &full.x).amax()
        );
        assert!((&fast.p - &full.p).amax() < 1e-6 * scale);
        // The mean differs only by the neglected curvature along the sensor
        // error directions (second order in error × interval): far below
        // each state's own standard deviation.
        for i in 0..n {
            assert!(
                (fast.x[i] - full.x[i]).abs() < 1e-3 * full.p[(i, i)].sqrt(),
                "state {i}"
            );
        }
        let at = |dt: f64| NominalAt {
            c_bn: quat_from_euler(0.1, -0.2, 2.0)
                .to_rotation_matrix()
                .into_inner(),
            vel_ned_mps: Vector3::new(8.0, -3.0, 0.5),
            accel_ned_mps2: Vector3::new(1.5, 0.7, -0.1),
            specific_force_ned_mps2: Vector3::new(1.5, 0.7, -9.9),
            omega_b_radps: Vector3::new(0.1, -0.2, 0.4),
            dt_back_s: dt,
        };
        let model = GpsModel {
            layout: &layout,
            pos_at: at(0.12),
            vel_at: at(0.2),
            lever_arm_b_m: Vector3::new(0.3, -0.1, -0.2),
            parts: GpsParts {
                position: true,
                vel_horizontal: true,
                vel_vertical: true,
            },
        };
        fast.x.fill(0.0);
        full = fast.clone();
        let (zf, pzzf, pxzf) = fast.predict_fast(&model).expect("fast");
        let (zu, pzzu, pxzu) = full.predict_full(&model).expect("full");
        println!(
            "measurement: |Δz̄| {:.2e}, |ΔPzz| {:.2e}, |ΔPxz| {:.2e}",
            (&zf - &zu).amax(),
            (&pzzf - &pzzu).amax(),
            (&pxzf - &pxzu).amax()
        );
        assert!(
            (&zf - &zu).amax() < 1e-9
                && (&pzzf - &pzzu).amax() < 1e-6 * pzzu.amax()
                && (&pxzf - &pxzu).amax() < 1e-6 * pxzu.amax()
        );
    }

    #[test]
    fn leading_cholesky_columns_match_the_full_factor() {
        let n = 10;
        let a = DMatrix::from_fn(n, n, |i, j| {
            ((i * 7 + j * 3) % 5) as f64 - 2.0 + (i == j) as u8 as f64 * 4.0
        });
        let p = &a * a.transpose();
        let full = p.clone().cholesky().expect("pd").l();
        let lead = leading_cholesky_columns(&p).expect("pd");
        assert!((lead - full.columns(0, 3)).amax() < 1e-9 * p.amax());
        let mut bad = p.clone();
        bad[(1, 1)] = -1.0;
        assert!(leading_cholesky_columns(&bad).is_none());
    }

    #[test]
    fn sandwich_equals_dense_product() {
        let n = 12;
        let mut f = DMatrix::<f64>::identity(n, n);
        for j in 0..n {
            f[(1, j)] = 0.1 * j as f64;
            f[(5, j)] = -0.05 * j as f64;
        }
        f[(9, 9)] = 0.9;
        let a = DMatrix::from_fn(n, n, |i, j| ((i * 7 + j * 3) % 5) as f64 - 2.0);
        let p = &a * a.transpose();
        assert!((sandwich(&f, &p) - &f * &p * f.transpose()).amax() < 1e-12);
        let rows = non_identity_rows(&f);
        assert_eq!(rows.iter().map(|r| r.0).collect::<Vec<_>>(), [1, 5, 9]);
        assert_eq!(rows[0].1.len(), n - 1, "the zero entry f[1][0] is skipped");
    }

    /// GIVEN a covariance whose attitude block is fine but which is
    /// indefinite further down (two accelerometer-bias entries correlated
    /// beyond 1; they reach the attitude only through velocity) WHEN the six-point propagation runs, which factorises only
    /// the attitude columns THEN within `FULL_CHECK_EVERY` calls the whole
    /// matrix is factorised, the loss found and repaired, and the
    /// propagation goes on positive definite.
    #[test]
    fn the_six_point_rule_still_checks_the_whole_covariance() {
        use crate::estimator::layout::StateSelection;
        let layout = StateLayout::new(&StateSelection::core_only());
        let n = layout.dim();
        let mut p = DMatrix::<f64>::identity(n, n) * 1e-2;
        p[(12, 13)] = 0.05;
        p[(13, 12)] = 0.05; // |ρ| = 5: indefinite
        assert!(p.clone().cholesky().is_none());
        assert!(
            leading_cholesky_columns(&p).is_some(),
            "attitude block fine"
        );
        let mut f = ErrorFilter::new(FilterKind::Nonlinear, layout, p);
        let mut seg = Segment::default();
        seg.add_step(
            &nalgebra::Matrix3::identity(),
            &nalgebra::Vector3::new(0.0, 0.0, 0.01),
            &nalgebra::Vector3::new(0.0, 0.0, -9.8),
            0.01,
            &nalgebra::Vector3::zeros(),
            &nalgebra::Vector3::zeros(),
            1e-6,
            true,
        );
        let decay = BiasDecay::NONE;
        let q = DVector::zeros(n);
        let mut calls = 0;
        while f.repairs == 0 && calls < FULL_CHECK_EVERY {
            // The estimator feeds the mean back after each propagation:
            // with a zero mean every call takes the six-point rule.
            f.x.fill(0.0);
            f.propagate(&seg, decay, &q).expect("propagates");
            calls += 1;
        }
        assert_eq!(f.repairs, 1, "repaired within {FULL_CHECK_EVERY} calls");
        f.propagate(&seg, decay, &q).expect("propagates");
        assert!(f.p.clone().cholesky().is_some(), "positive definite after");
    }

    #[test]
    fn repair_restores_positive_definiteness() {
        let layout = StateLayout::new(&StateSelection::core_only());
        let mut p = DMatrix::identity(15, 15);
        p[(0, 1)] = 2.0;
        p[(1, 0)] = 2.0; // indefinite
        let mut f = ErrorFilter::new(FilterKind::Nonlinear, layout, p);
        f.repair();
        assert!(f.p.clone().cholesky().is_some());
    }
}
