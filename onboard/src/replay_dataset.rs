//! `replay-dataset`: runs the estimator over the recorded drive `drive_0708`
//! with the outage protocol of its `FORMAT.md`, for the nonlinear filter and
//! the linearised baseline side by side.
//!
//! Per filter: one run with GNSS throughout (the RMS horizontal error against
//! RTK at every fixed epoch after the start), and one run per outage length
//! (15, 30, 60 s) with GNSS withheld in the three windows; the horizontal
//! error of the antenna position at the end of each window against RTK.

use std::io::Write;
use std::path::Path;
use std::time::Instant;

use mavins_core::estimator::history::{ned_offset, shift_position};
use mavins_core::estimator::outage_calibration::{OutageCalibration, OutageCalibrationConfig};
use mavins_core::estimator::{Estimator, EstimatorConfig, NavOutput};
use mavins_core::sample::GpsSample;
use mavins_core::strapdown::NavState;
use nalgebra::Vector3;
use serde::Serialize;

use crate::dataset::{Drive0708, OutageProtocol};

/// Horizontal error at the end of one outage window.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct WindowResult {
    /// Window start, GPS seconds of week.
    pub start_sow: f64,
    /// Window length, s.
    pub len_s: f64,
    /// Horizontal antenna-position error against RTK at the window's end, m.
    pub horiz_err_m: f64,
    /// The filter's own 1σ of that error at the window's end, m: the radial
    /// `√(σ_N² + σ_E²)` of its position covariance, so that for an honest
    /// filter `(horiz_err_m / horiz_sigma_m)²` averages 1.
    pub horiz_sigma_m: f64,
    /// The same 1σ calibrated by virtual outages flown on the run's data
    /// before the window ([`OutageCalibration`]), m; `None` without enough
    /// of them yet.
    pub horiz_sigma_calibrated_m: Option<f64>,
    /// The factor κ on the dead-reckoned variance growth that calibration
    /// applied (≥ 1).
    pub calibration_factor: Option<f64>,
}

/// What one filter achieved on the protocol.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FilterReport {
    /// Outage windows, all lengths.
    pub windows: Vec<WindowResult>,
    /// RMS horizontal error with GNSS present, m.
    pub rms_horiz_m: f64,
    /// Recorded time processed per wall-clock time, all runs together.
    pub realtime_factor: f64,
    /// IMU samples processed per run.
    pub imu_samples: u64,
    /// Error-state dimension.
    pub states: usize,
    /// Share of the with-GNSS run's solutions during which innovation
    /// matching was adding velocity noise (the configured densities were
    /// short of what the innovations showed), 0–1.
    pub innovation_matching_active_fraction: f64,
    /// The largest velocity noise it added, m/s²/√Hz.
    pub innovation_matching_max_mps2_rthz: f64,
    /// Gyro-bias steps the with-GNSS run flagged (`faults.gyro_bias_step`:
    /// corrections leaning beyond their predicted variance).
    pub gyro_bias_steps_flagged: u64,
}

/// Settings of a dataset replay beyond the estimator configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReplaySettings {
    /// Seconds after the start before the RMS with GNSS starts counting
    /// (the filter's convergence), s.
    pub rms_settle_s: f64,
    /// Initialise the gyro bias from the rest period's mean rate.
    pub gyro_bias_from_rest: bool,
}

impl Default for ReplaySettings {
    fn default() -> Self {
        Self {
            rms_settle_s: 0.0,
            gyro_bias_from_rest: true,
        }
    }
}

/// The estimator configuration for this recording: its lever arm, its
/// noise figures, RTK (post-processed, no latency) GNSS.
pub fn configure(base: EstimatorConfig, data: &Drive0708) -> EstimatorConfig {
    let mut c = base;
    c.lever_arm_b_m = data.lever_arm_b_m;
    c.gps.pos_latency_s = 0.0;
    c.gps.vel_latency_s = 0.0;
    c.heading_alignment = false;
    c
}

struct RunOutput {
    window_errors: Vec<WindowResult>,
    sq_sum: f64,
    count: u64,
    imu_samples: u64,
    recorded_s: f64,
    wall_s: f64,
    /// Solutions, and those with innovation matching active.
    solutions: u64,
    matched: u64,
    matched_max: f64,
    /// Gyro-bias steps the estimator flagged.
    gyro_bias_steps: u64,
}

fn antenna(out: &NavOutput, lever_b_m: &Vector3<f64>) -> mavins_core::geodesy::Geodetic {
    shift_position(&out.position, &(out.q_nb * lever_b_m))
}

/// The fields of each record of the navigation solution [`run_protocol`]
/// writes: 14 little-endian `f64` per IMU sample (IMU position, our time
/// base; the last three the filter's position 1σ north, east, down),
/// read with e.g. `numpy.fromfile(f, "<f8").reshape(-1, 14)`.
pub const NAV_RECORD_FIELDS: [&str; 14] = [
    "t_s",
    "lat_deg",
    "lon_deg",
    "h_m",
    "vn_mps",
    "ve_mps",
    "vd_mps",
    "qw",
    "qx",
    "qy",
    "qz",
    "sigma_n_m",
    "sigma_e_m",
    "sigma_d_m",
];

/// One record of the navigation solution. Binary, because formatting text
/// at the IMU rate (measured: `format!` with precisions halves the replay's
/// speed, `ryu` still costs a third) costs as much as the filter itself.
fn write_nav(w: &mut dyn Write, o: &NavOutput) -> std::io::Result<()> {
    let q = o.q_nb.quaternion();
    let fields: [f64; 14] = [
        o.t_us as f64 * 1e-6,
        o.position.lat_rad.to_degrees(),
        o.position.lon_rad.to_degrees(),
        o.position.h_m,
        o.vel_ned_mps.x,
        o.vel_ned_mps.y,
        o.vel_ned_mps.z,
        q.w,
        q.i,
        q.j,
        q.k,
        o.sigma_pos_ned_m.x,
        o.sigma_pos_ned_m.y,
        o.sigma_pos_ned_m.z,
    ];
    let mut rec = [0u8; 8 * NAV_RECORD_FIELDS.len()];
    for (chunk, v) in rec.chunks_exact_mut(8).zip(fields) {
        chunk.copy_from_slice(&v.to_le_bytes());
    }
    w.write_all(&rec)
}

fn run_once(
    data: &Drive0708,
    proto: &OutageProtocol,
    config: &EstimatorConfig,
    settings: &ReplaySettings,
    outage_len_s: Option<f64>,
    nav: &mut dyn Write,
    mut calibration: Option<&mut OutageCalibration>,
) -> Result<RunOutput, String> {
    let att = proto
        .initial_attitude(data)
        .map_err(|e| format!("initial attitude: {e}"))?;
    let start = data
        .epoch_near(proto.start_us, 125_000)
        .ok_or("no GNSS epoch at the protocol's start")?;
    let mut cal = mavins_core::imu_error::TriadCalibration::default();
    if settings.gyro_bias_from_rest {
        cal.bias = att.rest.gyro_radps;
    }
    let mut est = Estimator::with_calibration(*config, cal, Default::default());
    let lever = config.lever_arm_b_m;
    let first_imu = data
        .imu
        .iter()
        .position(|s| s.t_us >= start.t_us)
        .ok_or("no IMU data after the start")?;
    let t0 = data.imu[first_imu].t_us;
    let pos_imu = shift_position(
        &start.position,
        &(-(att.q_nb * lever) + start.vel_ned_mps * ((t0 - start.t_us) as f64 * 1e-6)),
    );
    let i = config.initial;
    est.initialise(
        NavState {
            t_us: t0,
            position: pos_imu,
            vel_ned_mps: start.vel_ned_mps,
            q_nb: att.q_nb,
        },
        Vector3::new(i.level_rad, i.level_rad, i.heading_rad),
        0.1,
        0.1,
    );
    let windows = outage_len_s.map(|l| proto.windows_us(l));
    let mut pending_window_ends: Vec<(u64, u64)> = windows.map(|w| w.to_vec()).unwrap_or_default();
    let gnss: Vec<GpsSample> = data
        .gnss
        .iter()
        .filter(|e| e.t_us > start.t_us)
        .map(|e| e.to_gps_sample())
        .collect();
    let mut gi = 0usize;
    let mut out = RunOutput {
        window_errors: Vec::new(),
        sq_sum: 0.0,
        count: 0,
        imu_samples: 0,
        recorded_s: 0.0,
        wall_s: 0.0,
        solutions: 0,
        matched: 0,
        matched_max: 0.0,
        gyro_bias_steps: 0,
    };
    let mut pending_rms: Option<u64> = None;
    let settle_us = t0 + (settings.rms_settle_s * 1e6) as u64;
    let wall = Instant::now();
    for s in &data.imu[first_imu..] {
        while gi < gnss.len() && gnss[gi].t_us <= s.t_us {
            let g = &gnss[gi];
            let withheld = outage_len_s.is_some_and(|l| proto.withheld(g.t_us, l));
            if !withheld {
                let _ = est.push_gps(g);
                if outage_len_s.is_none()
                    && g.fix_type == mavins_core::sample::GpsFixType::RtkFixed
                    && g.t_us >= settle_us
                {
                    pending_rms = Some(g.t_us);
                }
            }
            gi += 1;
        }
        let res = est.push_imu(s);
        out.imu_samples += 1;
        if let Some(c) = calibration.as_deref_mut() {
            c.push_imu(&est, s, res.as_ref().ok().and_then(|o| o.as_ref()));
        }
        let Ok(Some(o)) = res else { continue };
        // Every solution is written out (as KF-GINS writes its), inside the
        // timed loop.
        write_nav(nav, &o).map_err(|e| format!("writing the solution: {e}"))?;
        let added = est.health().innovation_matched_accel_noise;
        out.solutions += 1;
        if added > 0.0 {
            out.matched += 1;
            out.matched_max = out.matched_max.max(added);
        }
        if pending_rms.take().is_some() {
            if let Some(truth) = data.rtk_truth_at(o.t_us) {
                let d = ned_offset(&truth, &antenna(&o, &lever));
                out.sq_sum += d.xy().norm_squared();
                out.count += 1;
            }
        }
        pending_window_ends.retain(|&(ws, we)| {
            if o.t_us >= we {
                if let (Some(truth), Some(l)) = (data.rtk_truth_at(o.t_us), outage_len_s) {
                    let d = ned_offset(&truth, &antenna(&o, &lever));
                    out.window_errors.push(WindowResult {
                        start_sow: ws as f64 * 1e-6,
                        len_s: l,
                        horiz_err_m: d.xy().norm(),
                        horiz_sigma_m: o.sigma_pos_ned_m.xy().norm(),
                        horiz_sigma_calibrated_m: calibration.as_deref().and_then(|c| {
                            c.factor()
                                .map(|_| o.sigma_pos_ned_m.xy().norm() * c.sigma_ratio())
                        }),
                        calibration_factor: calibration.as_deref().and_then(|c| c.factor()),
                    });
                }
                false
            } else {
                true
            }
        });
    }
    nav.flush()
        .map_err(|e| format!("writing the solution: {e}"))?;
    out.wall_s = wall.elapsed().as_secs_f64();
    out.gyro_bias_steps = est.health().counters.gyro_bias_steps;
    out.recorded_s = data.imu.last().map_or(0.0, |l| (l.t_us - t0) as f64 * 1e-6);
    Ok(out)
}

/// Where the solution of the runs with `len_s` outages goes, beside the
/// with-GNSS file `nav_out`: `nonlinear.f64` → `nonlinear_outages_60s.f64`.
pub fn outage_nav_path(nav_out: &Path, len_s: f64) -> std::path::PathBuf {
    let stem = nav_out
        .file_stem()
        .map_or_else(|| "nav".into(), |s| s.to_string_lossy().into_owned());
    nav_out.with_file_name(format!("{stem}_outages_{len_s:.0}s.f64"))
}

fn open_nav(path: Option<&Path>) -> Result<Box<dyn Write>, String> {
    Ok(match path {
        Some(p) => {
            let f = std::fs::File::create(p)
                .map_err(|e| format!("cannot create {}: {e}", p.display()))?;
            Box::new(std::io::BufWriter::new(f))
        }
        None => Box::new(std::io::BufWriter::new(std::io::sink())),
    })
}

/// Runs the whole protocol for one estimator configuration. Every run
/// writes its solution at the IMU rate, inside the timing: to `nav_out`
/// ([`NAV_RECORD_FIELDS`]) for the with-GNSS run and to the files of
/// [`outage_nav_path`] for the outage runs when given, to a sink
/// otherwise.
pub fn run_protocol(
    data: &Drive0708,
    proto: &OutageProtocol,
    base: EstimatorConfig,
    settings: &ReplaySettings,
    nav_out: Option<&Path>,
    calibration: Option<OutageCalibrationConfig>,
    mut progress: impl FnMut(&str),
) -> Result<FilterReport, String> {
    let config = configure(base, data);
    let mut windows = Vec::new();
    let mut recorded = 0.0;
    let mut wall = 0.0;
    progress("with GNSS");
    let mut nav = open_nav(nav_out)?;
    let full = run_once(data, proto, &config, settings, None, &mut nav, None)?;
    drop(nav);
    recorded += full.recorded_s;
    wall += full.wall_s;
    for len in proto.outage_lengths_s {
        progress(&format!("{len:.0} s outages"));
        let mut nav = open_nav(nav_out.map(|p| outage_nav_path(p, len)).as_deref())?;
        let r = run_once(data, proto, &config, settings, Some(len), &mut nav, None)?;
        drop(nav);
        recorded += r.recorded_s;
        wall += r.wall_s;
        let mut errors = r.window_errors;
        if let Some(cal_cfg) = calibration {
            // Untimed: the virtual outages run copies of the estimator
            // beside it. The estimate is untouched, so the windows' errors
            // must come out identical.
            progress(&format!(
                "{len:.0} s outages, virtual outages for the calibrated σ"
            ));
            let mut cal = OutageCalibration::new(cal_cfg);
            let mut sink = std::io::sink();
            let c = run_once(
                data,
                proto,
                &config,
                settings,
                Some(len),
                &mut sink,
                Some(&mut cal),
            )?;
            if c.window_errors.len() != errors.len() {
                return Err("the calibrated run judged a different set of windows".into());
            }
            for (w, cw) in errors.iter_mut().zip(c.window_errors) {
                if cw.horiz_err_m != w.horiz_err_m {
                    return Err(format!(
                        "the virtual outages changed the estimate: window {} error {} m against {} m",
                        w.start_sow, cw.horiz_err_m, w.horiz_err_m
                    ));
                }
                w.horiz_sigma_calibrated_m = cw.horiz_sigma_calibrated_m;
                w.calibration_factor = cw.calibration_factor;
            }
        }
        windows.extend(errors);
    }
    Ok(FilterReport {
        windows,
        rms_horiz_m: if full.count > 0 {
            (full.sq_sum / full.count as f64).sqrt()
        } else {
            f64::NAN
        },
        realtime_factor: if wall > 0.0 {
            recorded / wall
        } else {
            f64::INFINITY
        },
        imu_samples: full.imu_samples,
        states: config.layout().dim(),
        innovation_matching_active_fraction: full.matched as f64 / full.solutions.max(1) as f64,
        innovation_matching_max_mps2_rthz: full.matched_max,
        gyro_bias_steps_flagged: full.gyro_bias_steps,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavins_core::geodesy::Geodetic;
    use nalgebra::UnitQuaternion;

    /// GIVEN the real drive with GNSS throughout
    /// WHEN the nonlinear filter runs with its defaults, then with
    /// innovation matching off
    /// THEN the RMS horizontal error meets the 0.15 m with matching
    /// (0.051 m on 2026-12-17) and is at least 2× worse without it (0.289
    /// m: three rough-road / hard-braking episodes where the gate rejected
    /// an RTK velocity the covariance could not explain, docs/ACCURACY.md);
    /// matching acts in a small part of the run, not throughout.
    #[test]
    fn innovation_matching_carries_the_real_drive_through_its_rough_patches() {
        let data = crate::dataset::tests::load();
        let proto = OutageProtocol::drive_0708();
        let settings = ReplaySettings::default();
        let run = |cfg: EstimatorConfig| {
            let config = configure(cfg, &data);
            let mut sink = std::io::sink();
            let r =
                run_once(&data, &proto, &config, &settings, None, &mut sink, None).expect("runs");
            let rms = (r.sq_sum / r.count.max(1) as f64).sqrt();
            (rms, r.matched as f64 / r.solutions.max(1) as f64)
        };
        let (on, active) = run(EstimatorConfig::default());
        let mut off_cfg = EstimatorConfig::default();
        off_cfg.innovation_matching.time_constant_s = 0.0;
        let (off, never) = run(off_cfg);
        println!(
            "RMS with GNSS: matching on {on:.3} m (active {:.1} % of the run), off {off:.3} m",
            100.0 * active
        );
        assert!(on <= 0.15, "RMS {on:.3} m");
        assert!(off >= 2.0 * on, "on {on:.3} m, off {off:.3} m");
        assert!((0.005..0.2).contains(&active), "active {active}");
        assert_eq!(never, 0.0);
    }

    /// GIVEN the real drive and a folder for the solutions
    /// WHEN the nonlinear filter runs the whole protocol with `nav_out`
    /// THEN the with-GNSS run and each outage length have their file of
    /// 14-f64 records, one per solution; in the 60 s outage file the
    /// position 1σ at each window's end is the report's `horiz_sigma_m`,
    /// and inside a window it grows far past the with-GNSS run's at the
    /// same instant (the outage withholds GNSS; the other run has it).
    #[test]
    fn nav_out_writes_every_run_and_the_outage_sigma_it_reports() {
        let data = crate::dataset::tests::load();
        let proto = OutageProtocol::drive_0708();
        let dir = std::env::temp_dir().join(format!("mavins-navout-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let full_path = dir.join("nonlinear.f64");
        let r = run_protocol(
            &data,
            &proto,
            EstimatorConfig::default(),
            &ReplaySettings::default(),
            Some(&full_path),
            None,
            |_| {},
        )
        .expect("runs");
        let read = |p: &Path| -> Vec<[f64; 14]> {
            let b = std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            assert_eq!(b.len() % (8 * 14), 0, "{}", p.display());
            b.chunks_exact(8 * 14)
                .map(|rec| {
                    let mut f = [0.0; 14];
                    for (v, c) in f.iter_mut().zip(rec.chunks_exact(8)) {
                        *v = f64::from_le_bytes(c.try_into().expect("8 bytes"));
                    }
                    f
                })
                .collect()
        };
        let full = read(&full_path);
        assert!(
            full.len() as u64 >= r.imu_samples / 2,
            "{} records",
            full.len()
        );
        for len in proto.outage_lengths_s {
            let recs = read(&outage_nav_path(&full_path, len));
            assert!(
                recs.len() > full.len() / 2,
                "{len} s: {} records",
                recs.len()
            );
        }
        let out = read(&dir.join("nonlinear_outages_60s.f64"));
        let at = |recs: &[[f64; 14]], t_s: f64| -> [f64; 14] {
            let i = recs.partition_point(|f| f[0] < t_s - 1e-9);
            recs[i.min(recs.len() - 1)]
        };
        let windows: Vec<&WindowResult> = r.windows.iter().filter(|w| w.len_s == 60.0).collect();
        assert_eq!(windows.len(), 3);
        for w in windows {
            let end = w.start_sow + w.len_s;
            let o = at(&out, end);
            let sigma = o[11].hypot(o[12]);
            assert!(
                (sigma - w.horiz_sigma_m).abs() <= 0.02 * w.horiz_sigma_m,
                "window {}: file σ {sigma:.2} m, report {:.2} m",
                w.start_sow,
                w.horiz_sigma_m
            );
            let with_gnss = at(&full, end);
            assert!(
                sigma > 20.0 * with_gnss[11].hypot(with_gnss[12]),
                "window {}: outage σ {sigma:.2} m, with GNSS {:.3} m",
                w.start_sow,
                with_gnss[11].hypot(with_gnss[12])
            );
            let mid = at(&out, w.start_sow + 30.0);
            assert!(mid[11].hypot(mid[12]) < sigma, "σ grows through the window");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// GIVEN the real drive, whose filter is over-confident in its outages
    /// (docs/ACCURACY.md: mean (error/σ)² 9.8 over the nine windows)
    /// WHEN the protocol runs with the virtual outages
    /// THEN every window keeps its error (run_protocol checks it bit for
    /// bit), no calibrated σ is below the filter's own, most windows are
    /// widened, and the mean (error/σ)² over the windows falls below 3 and
    /// below a third of the filter's own.
    #[test]
    fn virtual_outages_make_the_real_drives_outage_sigma_honest() {
        let data = crate::dataset::tests::load();
        let proto = OutageProtocol::drive_0708();
        let r = run_protocol(
            &data,
            &proto,
            EstimatorConfig::default(),
            &ReplaySettings::default(),
            None,
            Some(OutageCalibrationConfig::default()),
            |_| {},
        )
        .expect("runs");
        assert_eq!(r.windows.len(), 9);
        let mut widened = 0;
        for w in &r.windows {
            let c = w
                .horiz_sigma_calibrated_m
                .expect("a factor by every window");
            assert!(c >= w.horiz_sigma_m, "{w:?}");
            if w.calibration_factor.is_some_and(|k| k > 1.0) {
                widened += 1;
            }
        }
        let mean_sq = |s: &dyn Fn(&WindowResult) -> f64| {
            r.windows
                .iter()
                .map(|w| (w.horiz_err_m / s(w)).powi(2))
                .sum::<f64>()
                / r.windows.len() as f64
        };
        let own = mean_sq(&|w| w.horiz_sigma_m);
        let calibrated = mean_sq(&|w| w.horiz_sigma_calibrated_m.unwrap_or(f64::NAN));
        println!(
            "mean (error/σ)²: own {own:.2}, calibrated {calibrated:.2}; widened {widened} of 9"
        );
        assert!(widened >= 6, "widened {widened}");
        assert!(
            calibrated < 3.0 && calibrated < own / 3.0,
            "own {own:.2}, calibrated {calibrated:.2}"
        );
    }

    /// A record reads back as the documented 14 little-endian f64.
    #[test]
    fn nav_record_is_fourteen_little_endian_doubles() {
        let q = UnitQuaternion::from_euler_angles(0.1, -0.2, 1.5);
        let o = NavOutput {
            t_us: 1_500_000,
            position: Geodetic::from_degrees(40.5, -105.25, 1600.0),
            vel_ned_mps: Vector3::new(1.0, -2.0, 0.5),
            q_nb: q,
            sigma_pos_ned_m: Vector3::new(0.25, 0.5, 2.0),
            sigma_vel_ned_mps: Vector3::zeros(),
            sigma_att_rad: Vector3::zeros(),
            omega_b_radps: Vector3::zeros(),
        };
        let mut buf = Vec::new();
        write_nav(&mut buf, &o).expect("write");
        assert_eq!(buf.len(), 8 * NAV_RECORD_FIELDS.len());
        let v: Vec<f64> = buf
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
            .collect();
        let expect = [
            1.5, 40.5, -105.25, 1600.0, 1.0, -2.0, 0.5, q.w, q.i, q.j, q.k, 0.25, 0.5, 2.0,
        ];
        for (a, b) in v.iter().zip(expect) {
            assert!((a - b).abs() < 1e-9, "{v:?}");
        }
    }
}
