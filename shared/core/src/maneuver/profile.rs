//! The septic smoothstep that shapes every velocity change, height change,
//! yaw profile and segment blend of the truth trajectory.
//!
//! `σ(x) = 35x⁴ − 84x⁵ + 70x⁶ − 20x⁷` on `[0, 1]`, 0 before and 1 after.
//! Its first three derivatives vanish at both ends, so a profile shaped by it
//! joins a constant one with continuous acceleration *and jerk*: a
//! multirotor's body rate (which depends on jerk) stays continuous.

/// `σ` and its first three derivatives with respect to `x`, at `x`
/// (clamped: constant 0 before 0 and 1 after 1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Smoothstep {
    /// σ(x), dimensionless.
    pub value: f64,
    /// dσ/dx.
    pub d1: f64,
    /// d²σ/dx².
    pub d2: f64,
    /// d³σ/dx³.
    pub d3: f64,
}

/// Largest slope of σ, `σ'(½) = 35/16`: a change `Δ` spread over `T`
/// seconds peaks at a rate of `Δ · 35/16 / T`.
pub const SMOOTHSTEP_PEAK_SLOPE: f64 = 35.0 / 16.0;

/// The septic smoothstep and its derivatives at `x`.
pub fn smoothstep(x: f64) -> Smoothstep {
    if x <= 0.0 {
        return Smoothstep {
            value: 0.0,
            d1: 0.0,
            d2: 0.0,
            d3: 0.0,
        };
    }
    if x >= 1.0 {
        return Smoothstep {
            value: 1.0,
            d1: 0.0,
            d2: 0.0,
            d3: 0.0,
        };
    }
    let y = 1.0 - x;
    let x2 = x * x;
    Smoothstep {
        value: x2 * x2 * (35.0 + x * (-84.0 + x * (70.0 - 20.0 * x))),
        d1: 140.0 * x2 * x * y * y * y,
        d2: 420.0 * x2 * y * y * (1.0 - 2.0 * x),
        d3: 840.0 * x * y * (1.0 - 5.0 * x + 5.0 * x2),
    }
}

/// `Σ(x) = ∫₀ˣ σ(u) du`: 0 before 0, `Σ(1) + (x − 1)` after 1 (`Σ(1) = ½`).
pub fn smoothstep_integral(x: f64) -> f64 {
    if x <= 0.0 {
        0.0
    } else if x >= 1.0 {
        0.5 + (x - 1.0)
    } else {
        let x2 = x * x;
        x2 * x2 * x * (7.0 + x * (-14.0 + x * (10.0 - 2.5 * x)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn given_smoothstep_when_differentiated_numerically_then_matches_analytic() {
        let h = 1e-6;
        for i in 0..=40 {
            let x = -0.1 + 1.2 * i as f64 / 40.0;
            let s = smoothstep(x);
            let fd = |f: &dyn Fn(f64) -> f64| (f(x + h) - f(x - h)) / (2.0 * h);
            assert!((fd(&smoothstep_integral) - s.value).abs() < 1e-8, "x {x}");
            assert!((fd(&|u| smoothstep(u).value) - s.d1).abs() < 1e-7, "x {x}");
            assert!((fd(&|u| smoothstep(u).d1) - s.d2).abs() < 1e-6, "x {x}");
            assert!((fd(&|u| smoothstep(u).d2) - s.d3).abs() < 1e-5, "x {x}");
        }
        let mid = smoothstep(0.5);
        assert!((mid.d1 - SMOOTHSTEP_PEAK_SLOPE).abs() < 1e-14);
        assert!((smoothstep_integral(1.0) - 0.5).abs() < 1e-15);
        // Ends are flat to third order.
        for x in [0.0, 1.0] {
            let s = smoothstep(x);
            assert_eq!((s.d1, s.d2, s.d3), (0.0, 0.0, 0.0));
        }
    }
}
