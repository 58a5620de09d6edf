//! ArduPilot's harmonic notch filters on the gyro (`INS_HNTCH_*`,
//! `INS_HNTC2_*`), and the delay they put between a gyro sample's stamp and
//! the motion it describes.
//!
//! ArduPilot runs each enabled notch on every raw gyro sample, before its
//! low-pass filter ([`crate::lowpass`]); RAW_IMU and SCALED_IMU carry the
//! result. Each notch is a biquad (ArduPilot `NotchFilter`) with
//! attenuation A = 10^(−ATT/40) and a quality Q set by the bandwidth at the
//! base frequency (and kept for every harmonic). Its gain is 1 at DC, and
//! at low frequency it is a pure delay — its group delay at DC,
//!
//! τ = α (1 − A²) / (1 − cos ω) samples, α = sin ω / (2Q), ω = 2π f / f_s
//!
//! ([`notch_dc_group_delay_s`]; (1 − A²) / (2π Q f) s for f ≪ f_s): 1.12 ms
//! for the defaults' 80 Hz notch at 1 kHz, 0.53 ms for its second harmonic.
//! A harmonic notch is one such notch per harmonic in `HMNCS`, times two,
//! three or five (the double, triple and quintuple notch of `OPTS`), times
//! the number of noise
//! sources tracked (multi-source: one per motor with ESC telemetry, three
//! peaks with the FFT), so the delays add up to several milliseconds —
//! about 11 ms for per-motor notches at 50 Hz on a quad.
//!
//! The delay is that at `FREQ`: ArduPilot's dynamic notches track the noise
//! at or above it (the throttle notch reads `FREQ` at the hover reference,
//! the others take it as their minimum), and the delay falls as 1/f, so
//! in flight the true delay is at most this (`FM_RAT` below 1 lets the
//! throttle notch go lower in descents; not modelled).

use nalgebra::Vector3;

/// ArduPilot's gyro backend rate the notches run at, Hz: "typically 1 kHz"
/// (its `INS_HNTCH_FREQ` documentation). At 8 kHz the default notch's delay
/// is 4 % longer (1.72 against 1.65 ms).
pub const ARDUPILOT_GYRO_BACKEND_HZ: f64 = 1000.0;
/// ArduPilot enables a notch only below this fraction of its rate.
const NYQUIST_FRACTION: f64 = 0.48;
/// Most harmonics ArduPilot takes (`HMNCS` is 16 bits).
const MAX_HARMONICS: u32 = 16;
/// Most biquads taken in one harmonic notch (ArduPilot's
/// `HAL_HNF_MAX_FILTERS`, 24–54 depending on the board; it refuses to boot
/// with more).
const MAX_BIQUADS: usize = 54;

/// `INS_HNTCH_OPTS` bits: double notch, multi-source, on all IMUs, triple
/// notch, quintuple notch.
const OPT_DOUBLE: u32 = 1 << 0;
const OPT_MULTI_SOURCE: u32 = 1 << 1;
/// The notch runs on every IMU, not only the primary one.
pub const OPT_ALL_IMUS: u32 = 1 << 3;
const OPT_TRIPLE: u32 = 1 << 4;
const OPT_QUINTUPLE: u32 = 1 << 6;
/// `INS_HNTCH_MODE` values that track several sources in multi-source.
const MODE_ESC_TELEMETRY: u32 = 3;
const MODE_GYRO_FFT: u32 = 4;
/// Peaks ArduPilot's FFT tracks in multi-source.
const FFT_PEAKS: u8 = 3;

/// One of ArduPilot's harmonic notch filters as configured.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct HarmonicNotch {
    /// `FREQ`: the base centre frequency, Hz.
    pub base_hz: f64,
    /// `BW`: the bandwidth at the base frequency, Hz.
    pub bandwidth_hz: f64,
    /// `ATT`: the attenuation at the centre, dB.
    pub attenuation_db: f64,
    /// `HMNCS`: bit n set = a notch at (n + 1) × the base frequency.
    pub harmonics: u32,
    /// Notches per harmonic and source: 1, 2 (double), 3 (triple) or 5
    /// (quintuple).
    pub composite: u8,
    /// Noise sources each notched (multi-source), 1 otherwise.
    pub sources: u8,
}

impl HarmonicNotch {
    /// ArduPilot's defaults once `INS_HNTCH_ENABLE` = 1: 80 Hz, 40 Hz wide,
    /// 40 dB, the first two harmonics, single notches.
    pub const ARDUPILOT_DEFAULT: Self = Self {
        base_hz: 80.0,
        bandwidth_hz: 40.0,
        attenuation_db: 40.0,
        harmonics: 3,
        composite: 1,
        sources: 1,
    };

    /// The notch ArduPilot builds from its parameters `FREQ`, `BW`, `ATT`,
    /// `HMNCS`, `OPTS` and `MODE`, on a vehicle with `motors` motors (the
    /// sources of multi-source notches with ESC telemetry). Double wins
    /// over triple, triple over quintuple, as in ArduPilot; multi-source
    /// counts only with ESC telemetry (one per motor) or the FFT (three
    /// peaks).
    pub fn from_ardupilot_params(
        freq_hz: f64,
        bw_hz: f64,
        att_db: f64,
        hmncs: u32,
        opts: u32,
        mode: u32,
        motors: u8,
    ) -> Self {
        let composite = if opts & OPT_DOUBLE != 0 {
            2
        } else if opts & OPT_TRIPLE != 0 {
            3
        } else if opts & OPT_QUINTUPLE != 0 {
            5
        } else {
            1
        };
        let sources = match (opts & OPT_MULTI_SOURCE != 0, mode) {
            (true, MODE_ESC_TELEMETRY) => motors.max(1),
            (true, MODE_GYRO_FFT) => FFT_PEAKS,
            _ => 1,
        };
        Self {
            base_hz: freq_hz,
            bandwidth_hz: bw_hz,
            attenuation_db: att_db,
            harmonics: hmncs & ((1 << MAX_HARMONICS) - 1),
            composite,
            sources,
        }
    }

    /// Whether ArduPilot would build it: finite, a positive frequency and
    /// bandwidth, an attenuation 0–100 dB, 1, 2, 3 or 5 notches per
    /// harmonic, 1–16 sources.
    pub fn is_valid(&self) -> bool {
        self.base_hz.is_finite()
            && self.base_hz > 0.0
            && self.bandwidth_hz.is_finite()
            && self.bandwidth_hz > 0.0
            && (0.0..=100.0).contains(&self.attenuation_db)
            && matches!(self.composite, 1 | 2 | 3 | 5)
            && (1..=16).contains(&self.sources)
    }

    /// The base frequency ArduPilot's `HarmonicNotchFilter::init` uses at
    /// `sample_hz`: `FREQ` kept within [0.52 BW, 0.48 f_s], Hz.
    fn base_at_hz(&self, sample_hz: f64) -> f64 {
        // As ArduPilot's constrain_float (no panic when the bounds cross).
        self.base_hz
            .max(0.52 * self.bandwidth_hz)
            .min(NYQUIST_FRACTION * sample_hz)
    }

    /// A (attenuation as a gain) and Q of each biquad at `sample_hz`, as
    /// ArduPilot's `calculate_A_and_Q` on the base frequency it uses and
    /// the bandwidth shared by the composite notches; None when it builds
    /// no filter.
    pub fn a_and_q(&self, sample_hz: f64) -> Option<(f64, f64)> {
        if !(self.is_valid() && sample_hz.is_finite() && sample_hz > 0.0) {
            return None;
        }
        let base = self.base_at_hz(sample_hz);
        let a = 10f64.powf(-self.attenuation_db / 40.0);
        let bw = self.bandwidth_hz / f64::from(self.composite);
        if base <= 0.5 * bw {
            return None;
        }
        let octaves = (base / (base - 0.5 * bw)).log2() * 2.0;
        let p = 2f64.powf(octaves);
        let q = p.sqrt() / (p - 1.0);
        (q.is_finite() && q > 0.0).then_some((a, q))
    }

    /// The biquads' centre frequencies at `sample_hz`, Hz, as ArduPilot
    /// enables them: per harmonic below 0.48 `sample_hz` and per source,
    /// the centre and (double, triple) the two spread by ±s = ±BW / (32 f)
    /// around it, (quintuple) also the two at ±2s; at most 54.
    pub fn centres_hz(&self, sample_hz: f64) -> Vec<f64> {
        let mut out = Vec::new();
        if self.a_and_q(sample_hz).is_none() {
            return out;
        }
        let limit = NYQUIST_FRACTION * sample_hz;
        let base = self.base_at_hz(sample_hz);
        let spread = self.bandwidth_hz / (32.0 * base);
        for n in 0..MAX_HARMONICS {
            let f = base * f64::from(n + 1);
            if self.harmonics & (1 << n) == 0 || f >= limit {
                continue;
            }
            let mut one = Vec::new();
            if self.composite != 2 {
                one.push(f);
            }
            if self.composite > 1 {
                one.extend([f * (1.0 - spread), f * (1.0 + spread)]);
            }
            if self.composite > 3 {
                one.extend([f * (1.0 - 2.0 * spread), f * (1.0 + 2.0 * spread)]);
            }
            for _ in 0..self.sources {
                out.extend(one.iter().copied());
            }
        }
        out.truncate(MAX_BIQUADS);
        out
    }

    /// The gyro's delay through all of it run at `sample_hz`, s: the sum
    /// of the biquads' DC group delays. 0 when it builds no filter.
    pub fn delay_s(&self, sample_hz: f64) -> f64 {
        let Some((a, q)) = self.a_and_q(sample_hz) else {
            return 0.0;
        };
        self.centres_hz(sample_hz)
            .into_iter()
            .map(|f| notch_dc_group_delay_s(sample_hz, f, a, q))
            .sum()
    }

    /// The filter ArduPilot runs at `sample_hz`.
    pub fn filter(&self, sample_hz: f64) -> HarmonicNotchFilter {
        let stages = match self.a_and_q(sample_hz) {
            Some((a, q)) => self
                .centres_hz(sample_hz)
                .into_iter()
                .map(|f| NotchBiquad::new(sample_hz, f, a, q))
                .collect(),
            None => Vec::new(),
        };
        HarmonicNotchFilter { stages }
    }
}

/// The DC group delay of ArduPilot's notch biquad centred at `center_hz`,
/// attenuation gain `a`, quality `q`, run at `sample_hz`, s (see the
/// [module documentation](self)). 0 for a centre outside (0, f_s / 2).
pub fn notch_dc_group_delay_s(sample_hz: f64, center_hz: f64, a: f64, q: f64) -> f64 {
    if !(center_hz > 0.0 && center_hz < 0.5 * sample_hz && q > 0.0) {
        return 0.0;
    }
    let w = 2.0 * std::f64::consts::PI * center_hz / sample_hz;
    let alpha = w.sin() / (2.0 * q);
    alpha * (1.0 - a * a) / (1.0 - w.cos()) / sample_hz
}

/// ArduPilot's `NotchFilter` on a triad (direct form I).
#[derive(Debug, Clone, PartialEq)]
pub struct NotchBiquad {
    b0: f64,
    b1: f64,
    b2: f64,
    a0_inv: f64,
    a2: f64,
    x: [Vector3<f64>; 2],
    y: [Vector3<f64>; 2],
    started: bool,
}

impl NotchBiquad {
    /// The notch at `center_hz` with gain `a` and quality `q`, run at
    /// `sample_hz`.
    pub fn new(sample_hz: f64, center_hz: f64, a: f64, q: f64) -> Self {
        let w = 2.0 * std::f64::consts::PI * center_hz / sample_hz;
        let alpha = w.sin() / (2.0 * q);
        Self {
            b0: 1.0 + alpha * a * a,
            b1: -2.0 * w.cos(),
            b2: 1.0 - alpha * a * a,
            a0_inv: 1.0 / (1.0 + alpha),
            a2: 1.0 - alpha,
            x: [Vector3::zeros(); 2],
            y: [Vector3::zeros(); 2],
            started: false,
        }
    }

    /// Filters one sample. The first one starts the filter settled at its
    /// value (ArduPilot starts from zero, a transient of a few ms at boot).
    pub fn apply(&mut self, s: &Vector3<f64>) -> Vector3<f64> {
        if !self.started {
            self.x = [*s; 2];
            self.y = [*s; 2];
            self.started = true;
        }
        // a1 = b1, as in ArduPilot.
        let out = (s * self.b0 + self.x[0] * self.b1 + self.x[1] * self.b2
            - self.y[0] * self.b1
            - self.y[1] * self.a2)
            * self.a0_inv;
        self.x = [*s, self.x[0]];
        self.y = [out, self.y[0]];
        out
    }
}

/// A harmonic notch's biquads in series.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct HarmonicNotchFilter {
    stages: Vec<NotchBiquad>,
}

impl HarmonicNotchFilter {
    /// Filters one sample through every biquad.
    pub fn apply(&mut self, s: &Vector3<f64>) -> Vector3<f64> {
        self.stages.iter_mut().fold(*s, |x, f| f.apply(&x))
    }

    /// Takes over `other`'s past inputs and outputs, stage by stage (the
    /// same notch rebuilt for another rate keeps running smoothly).
    pub fn take_state_from(&mut self, other: &Self) {
        for (s, o) in self.stages.iter_mut().zip(&other.stages) {
            s.x = o.x;
            s.y = o.y;
            s.started = o.started;
        }
    }

    /// Its biquads.
    pub fn len(&self) -> usize {
        self.stages.len()
    }

    /// True when it has none (passes samples unchanged).
    pub fn is_empty(&self) -> bool {
        self.stages.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// How far the output of `f` run at `fs` lags a ramp, once settled, s:
    /// measured, not computed from the coefficients.
    fn ramp_lag_s(mut f: HarmonicNotchFilter, fs: f64) -> f64 {
        let slope = 0.7;
        let n = (2.0 * fs) as usize;
        let mut out = Vector3::zeros();
        for k in 0..n {
            out = f.apply(&Vector3::repeat(slope * k as f64 / fs));
        }
        let t_last = (n - 1) as f64 / fs;
        (t_last - out.x / slope).max(0.0)
    }

    /// GIVEN ArduPilot's notches WHEN a ramp runs through them THEN the
    /// output lags it by the summed DC group delays (and, far below the
    /// rate, by the continuous limit (1 − A²) / (2πQf)); its DC gain is 1.
    #[test]
    fn a_ramp_lags_the_notches_by_their_dc_group_delay() {
        let quad_esc = HarmonicNotch::from_ardupilot_params(50.0, 25.0, 40.0, 3, 2, 3, 4);
        let double = HarmonicNotch::from_ardupilot_params(80.0, 40.0, 40.0, 1, 1, 1, 4);
        let triple = HarmonicNotch::from_ardupilot_params(120.0, 60.0, 30.0, 7, 16, 1, 4);
        let quintuple = HarmonicNotch::from_ardupilot_params(60.0, 30.0, 40.0, 1, 64, 1, 4);
        // FREQ at BW / 2: ArduPilot takes 0.52 BW = 104 Hz.
        let wide = HarmonicNotch::from_ardupilot_params(80.0, 200.0, 40.0, 1, 0, 0, 4);
        for (name, n, fs) in [
            ("default", HarmonicNotch::ARDUPILOT_DEFAULT, 1000.0),
            ("default at 8 kHz", HarmonicNotch::ARDUPILOT_DEFAULT, 8000.0),
            ("default at 200 Hz", HarmonicNotch::ARDUPILOT_DEFAULT, 200.0),
            ("per-motor, quad", quad_esc, 1000.0),
            ("double", double, 1000.0),
            ("triple, 3 harmonics", triple, 1000.0),
            ("quintuple", quintuple, 1000.0),
            ("FREQ below BW / 2", wide, 1000.0),
        ] {
            let predicted = n.delay_s(fs);
            let lag = ramp_lag_s(n.filter(fs), fs);
            println!(
                "{name}: {} biquads, delay {:.4} ms, ramp lag {:.4} ms",
                n.filter(fs).len(),
                predicted * 1e3,
                lag * 1e3
            );
            assert!(
                (lag - predicted).abs() < 1e-7,
                "{name}: {lag} vs {predicted}"
            );
            assert!(predicted > 0.0);
        }
        // The defaults at 1 kHz: 80 and 160 Hz; the continuous limit of
        // the first is within 3 %.
        let (a, q) = HarmonicNotch::ARDUPILOT_DEFAULT
            .a_and_q(1000.0)
            .expect("builds");
        assert_eq!(
            HarmonicNotch::ARDUPILOT_DEFAULT.centres_hz(1000.0),
            [80.0, 160.0]
        );
        let first = notch_dc_group_delay_s(1000.0, 80.0, a, q);
        let limit = (1.0 - a * a) / (2.0 * std::f64::consts::PI * q * 80.0);
        assert!((first / limit - 1.0).abs() < 0.03, "{first} vs {limit}");
        // At 200 Hz the second harmonic is above 0.48 fs: not built.
        assert_eq!(HarmonicNotch::ARDUPILOT_DEFAULT.centres_hz(200.0), [80.0]);
        // Per-motor notches on a quad: 4 × 2 biquads, about 11 ms.
        assert_eq!(quad_esc.centres_hz(1000.0).len(), 8);
        let d = quad_esc.delay_s(1000.0);
        assert!((0.009..0.012).contains(&d), "{d}");
        // Double: two biquads per harmonic, spread ±BW/(32f) = ±1.56 %.
        let c = double.centres_hz(1000.0);
        assert_eq!(c.len(), 2);
        assert!((c[0] - 80.0 * (1.0 - 40.0 / 2560.0)).abs() < 1e-9, "{c:?}");
        assert_eq!(triple.centres_hz(1000.0).len(), 9);
        assert_eq!(quintuple.centres_hz(1000.0).len(), 5);
        assert_eq!(wide.centres_hz(1000.0), [104.0]);
    }

    #[test]
    fn the_notch_passes_low_frequencies_and_removes_its_centre() {
        let n = HarmonicNotch::ARDUPILOT_DEFAULT;
        let fs = 1000.0;
        let amplitude_out = |f_hz: f64| {
            let mut filt = n.filter(fs);
            let mut peak = 0.0f64;
            for k in 0..4000 {
                let t = k as f64 / fs;
                let y = filt.apply(&Vector3::repeat(
                    (2.0 * std::f64::consts::PI * f_hz * t).sin(),
                ));
                if k > 2000 {
                    peak = peak.max(y.x.abs());
                }
            }
            peak
        };
        let dc = amplitude_out(1.0);
        let centre = amplitude_out(80.0);
        println!("gain at 1 Hz {dc:.4}, at 80 Hz {centre:.4}");
        assert!((dc - 1.0).abs() < 1e-3);
        // 40 dB: 0.01.
        assert!(centre < 0.02, "{centre}");
    }

    #[test]
    fn what_ardupilot_would_not_build_delays_nothing() {
        let d = HarmonicNotch::ARDUPILOT_DEFAULT;
        for bad in [
            HarmonicNotch {
                base_hz: f64::NAN,
                ..d
            },
            HarmonicNotch {
                base_hz: -80.0,
                ..d
            },
            HarmonicNotch { composite: 4, ..d },
            HarmonicNotch {
                bandwidth_hz: 0.0,
                ..d
            },
            HarmonicNotch { composite: 0, ..d },
            HarmonicNotch { sources: 0, ..d },
        ] {
            assert!(!bad.is_valid(), "{bad:?}");
            assert_eq!(bad.delay_s(1000.0), 0.0);
            assert!(bad.filter(1000.0).is_empty());
        }
        assert_eq!(HarmonicNotch { harmonics: 0, ..d }.delay_s(1000.0), 0.0);
        assert_eq!(d.delay_s(f64::NAN), 0.0);
        // Double wins over triple; multi-source counts only with ESC
        // telemetry or the FFT.
        let both = HarmonicNotch::from_ardupilot_params(80.0, 40.0, 40.0, 1, 1 | 16, 1, 4);
        assert_eq!(both.composite, 2);
        let throttle = HarmonicNotch::from_ardupilot_params(80.0, 40.0, 40.0, 1, 2, 1, 4);
        assert_eq!(throttle.sources, 1);
        let fft = HarmonicNotch::from_ardupilot_params(80.0, 40.0, 40.0, 1, 2, 4, 4);
        assert_eq!(fft.sources, 3);
        let hexa = HarmonicNotch::from_ardupilot_params(80.0, 40.0, 40.0, 1, 2, 3, 6);
        assert_eq!(hexa.sources, 6);
    }
}
