//! Horizontal accelerometer bias from yaw turns while hovering (or turning
//! in place), before the filter navigates.
//!
//! At rest or in a steady hover the specific force is gravity, fixed in the
//! navigation frame: in the body frame its horizontal part is a
//! navigation-fixed vector `c` (the tilt, × g) seen through the yaw turned
//! since the start, plus the body-fixed accelerometer bias `b`:
//!
//! ```text
//! f_xy(t) = R(θ(t))ᵀ c + b_xy,      θ(t) = ∫ ω_z dt  (compensated gyro)
//! ```
//!
//! With θ spanning 60° or more, `c` and `b_xy` separate: a linear
//! least-squares fit (four unknowns) over blocks of [`BLOCK_S`]. Without the
//! turn a body-x bias and a pitch error are the same thing, and once the
//! filter runs in level flight, the tilt it inherits costs heading in every
//! later turn (a body-x bias looks like a heading error in a steady turn).
//! This is the paper's testing maneuver in its simplest form, taken from the
//! yaw turns multirotors make anyway before they set off.
//!
//! Pure: the caller says with each sample whether the vehicle is holding
//! still horizontally (GPS speed), and time comes with the samples.

use nalgebra::{Matrix4, Vector2, Vector3, Vector4};

/// Length of an averaging block, s.
pub const BLOCK_S: f64 = 0.25;

/// Smallest yaw span that separates tilt from bias, rad (60°; the σ of the
/// fit carries the conditioning of shorter spans).
pub const MIN_YAW_SPAN_RAD: f64 = std::f64::consts::FRAC_PI_3;

/// Fewest blocks in a fit.
const MIN_BLOCKS: usize = 12;

/// Lower bound of the reported σ, m/s² (vibration, the hover's own
/// accelerations, scale factors).
const MIN_SIGMA_MPS2: f64 = 0.003;

/// A horizontal accelerometer-bias measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HoverAccelBias {
    /// Bias, body FRD x and y, m/s².
    pub bias_xy_mps2: Vector2<f64>,
    /// Its 1σ (both axes), m/s².
    pub sigma_mps2: f64,
    /// Mean specific force along body z over the fit, m/s² (≈ −g): the
    /// fit measures `δb_xy + δM_{xz,yz}·f_z`, the accelerometer's
    /// misalignment towards z being indistinguishable from bias in a hover.
    pub mean_fz_mps2: f64,
    /// Yaw span of the fit, rad.
    pub yaw_span_rad: f64,
    /// Blocks used.
    pub blocks: usize,
}

/// Accumulates hover blocks and fits tilt and bias; see the
/// [module documentation](self).
#[derive(Debug, Clone, Default)]
pub struct HoverBiasFit {
    yaw_rad: f64,
    block_t_s: f64,
    block_f: Vector2<f64>,
    block_fz: f64,
    block_yaw: f64,
    block_n: usize,
    block_still: bool,
    normal: Matrix4<f64>,
    rhs: Vector4<f64>,
    sum_f2: f64,
    sum_fz: f64,
    rows: usize,
    yaw_min: f64,
    yaw_max: f64,
}

impl HoverBiasFit {
    /// An empty fit.
    pub fn new() -> Self {
        Self {
            block_still: true,
            ..Self::default()
        }
    }

    /// Starts over (after a jump in the compensation, or a restart).
    pub fn reset(&mut self) {
        *self = Self::new();
    }

    /// One compensated IMU sample over `dt_s` s; `holding` when the vehicle
    /// holds its horizontal position (GPS speed small and steady).
    pub fn push(
        &mut self,
        dt_s: f64,
        gyro_radps: &Vector3<f64>,
        accel_mps2: &Vector3<f64>,
        holding: bool,
    ) {
        if !(dt_s > 0.0 && dt_s < 0.1) {
            return;
        }
        self.yaw_rad += gyro_radps.z * dt_s;
        self.block_f += accel_mps2.xy();
        self.block_fz += accel_mps2.z;
        self.block_yaw += self.yaw_rad;
        self.block_n += 1;
        self.block_still &= holding;
        self.block_t_s += dt_s;
        if self.block_t_s < BLOCK_S {
            return;
        }
        let n = self.block_n as f64;
        if self.block_still {
            self.add_row(self.block_yaw / n, self.block_f / n);
            self.sum_fz += self.block_fz / n;
        }
        self.block_t_s = 0.0;
        self.block_f = Vector2::zeros();
        self.block_fz = 0.0;
        self.block_yaw = 0.0;
        self.block_n = 0;
        self.block_still = true;
    }

    fn add_row(&mut self, yaw: f64, f: Vector2<f64>) {
        let (s, c) = yaw.sin_cos();
        // Unknowns [c_x, c_y, b_x, b_y].
        let hx = Vector4::new(c, s, 1.0, 0.0);
        let hy = Vector4::new(-s, c, 0.0, 1.0);
        self.normal += hx * hx.transpose() + hy * hy.transpose();
        self.rhs += hx * f.x + hy * f.y;
        self.sum_f2 += f.norm_squared();
        if self.rows == 0 {
            self.yaw_min = yaw;
            self.yaw_max = yaw;
        }
        self.yaw_min = self.yaw_min.min(yaw);
        self.yaw_max = self.yaw_max.max(yaw);
        self.rows += 1;
    }

    /// The fit, once the yaw has turned by at least [`MIN_YAW_SPAN_RAD`]
    /// over at least 12 hover blocks.
    pub fn estimate(&self) -> Option<HoverAccelBias> {
        let span = self.yaw_max - self.yaw_min;
        if self.rows < MIN_BLOCKS || span < MIN_YAW_SPAN_RAD {
            return None;
        }
        let inv = self.normal.try_inverse()?;
        let x = inv * self.rhs;
        // Residual sum of squares: Σf² − xᵀ rhs (normal equations).
        let dof = (2 * self.rows).saturating_sub(4).max(1) as f64;
        let rss = (self.sum_f2 - x.dot(&self.rhs)).max(0.0);
        let var = rss / dof;
        let sigma = (var * inv[(2, 2)].max(inv[(3, 3)]))
            .sqrt()
            .max(MIN_SIGMA_MPS2);
        sigma.is_finite().then_some(HoverAccelBias {
            bias_xy_mps2: Vector2::new(x[2], x[3]),
            sigma_mps2: sigma,
            yaw_span_rad: span,
            mean_fz_mps2: self.sum_fz / self.rows as f64,
            blocks: self.rows,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A hovering body, tilted by `tilt` (NED-fixed, m/s² of horizontal
    /// specific force), yawing at `rate` rad/s, with accelerometer bias `b`.
    fn feed(
        fit: &mut HoverBiasFit,
        secs: f64,
        rate: f64,
        tilt: Vector2<f64>,
        b: Vector2<f64>,
        holding: bool,
    ) {
        let dt = 0.005;
        let mut yaw = 0.0f64;
        for k in 0..(secs / dt) as usize {
            // Deterministic "noise": a 7 Hz vibration.
            let vib = 0.05 * (k as f64 * dt * 7.0 * std::f64::consts::TAU).sin();
            let (s, c) = yaw.sin_cos();
            let f = Vector2::new(c * tilt.x + s * tilt.y, -s * tilt.x + c * tilt.y) + b;
            fit.push(
                dt,
                &Vector3::new(0.0, 0.0, rate),
                &Vector3::new(f.x + vib, f.y - vib, -9.81),
                holding,
            );
            yaw += rate * dt;
        }
    }

    #[test]
    fn a_turn_separates_tilt_from_bias() {
        let b = Vector2::new(0.12, -0.07);
        let tilt = Vector2::new(0.03, 0.05);
        let mut fit = HoverBiasFit::new();
        // 10 s at 15 °/s: 150°.
        feed(&mut fit, 10.0, 15f64.to_radians(), tilt, b, true);
        let e = fit.estimate().expect("turned enough");
        assert!((e.bias_xy_mps2 - b).norm() < 0.005, "{e:?}");
        assert!(e.sigma_mps2 < 0.01, "{e:?}");
        assert!(e.yaw_span_rad > 2.0);
    }

    #[test]
    fn no_turn_or_no_hold_gives_nothing() {
        let b = Vector2::new(0.12, -0.07);
        let mut fit = HoverBiasFit::new();
        feed(&mut fit, 10.0, 0.0, Vector2::zeros(), b, true);
        assert!(fit.estimate().is_none(), "no yaw span");
        let mut fit = HoverBiasFit::new();
        feed(
            &mut fit,
            10.0,
            15f64.to_radians(),
            Vector2::zeros(),
            b,
            false,
        );
        assert!(fit.estimate().is_none(), "not holding position");
    }

    #[test]
    fn a_slow_turn_is_only_weakly_informative() {
        // 6 s at 15 °/s = 90°: just enough; σ reflects the weaker geometry
        // and the vibration.
        let b = Vector2::new(-0.2, 0.1);
        let mut fit = HoverBiasFit::new();
        feed(
            &mut fit,
            6.5,
            15f64.to_radians(),
            Vector2::new(0.02, 0.0),
            b,
            true,
        );
        let e = fit.estimate().expect("a quarter turn is more than enough");
        assert!(
            (e.bias_xy_mps2 - b).norm() < 3.0 * e.sigma_mps2 + 0.005,
            "{e:?}"
        );
    }
}
