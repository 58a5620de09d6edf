//! Plain line mode (`--lines`): one status line per vehicle per period and
//! one line per alert, greppable, for headless use and logs.
//!
//! ```text
//! t=  52.0 sys=1 NAV gps=LOST outage=7.0s sigma_h=3.21m sigma_v=4.10m ttl_fit=14.2s ttl_onb=18.0s ratios(vel,pos,hgt)=0.05,0.12,0.03 ap=0.10,0.20,0.30
//! t=  52.3 ALERT sys=1 WARNING GCS: sigma_h 3.3 m, limit 10 m in 14 s
//! ```

use crate::tracker::{Alert, Vehicle};

fn f(x: f64, prec: usize) -> String {
    if x.is_finite() {
        format!("{x:.prec$}")
    } else {
        "-".into()
    }
}

/// Phase name from the onboard `PHASE` value.
pub fn phase_name(phase: f64) -> &'static str {
    if !phase.is_finite() {
        "?"
    } else if phase >= 1.5 {
        "NAV"
    } else if phase >= 0.5 {
        "ALIGN"
    } else {
        "WAIT"
    }
}

/// The status line of one vehicle at local time `t_s`.
pub fn status_line(v: &Vehicle, t_s: f64) -> String {
    let ob = &v.onboard;
    let (gps, outage, ttl) = match &v.outage {
        Some(o) => (
            "LOST",
            format!("{:.1}s", t_s - o.start_s),
            o.ttl_fit_s.map_or("-".into(), |t| format!("{t:.1}s")),
        ),
        None => ("OK", "-".into(), "-".into()),
    };
    let ap = &v.autopilot.ratios;
    format!(
        "t={:>7.1} sys={} {} gps={} outage={} sigma_h={}m sigma_v={}m ttl_fit={} ttl_onb={}s ratios(vel,pos,hgt)={},{},{} nis={} ap={},{},{} hdg_learnt={} im_acc={} dr_kappa={}",
        t_s,
        v.system_id,
        if v.has_onboard { phase_name(ob.phase) } else { "NO-INS" },
        gps,
        outage,
        f(ob.sigma_h_m, 2),
        f(ob.sigma_v_m, 2),
        ttl,
        f(ob.ttl_onboard_s, 1),
        f(ob.ratios.vel, 2),
        f(ob.ratios.pos_h, 2),
        f(ob.ratios.pos_v, 2),
        f(ob.nis, 2),
        f(ap.vel, 2),
        f(ap.pos_h, 2),
        f(ap.pos_v, 2),
        f(ob.heading_learnt_ratio, 2),
        f(ob.innovation_matched_accel_noise, 3),
        f(ob.outage_sigma_factor, 1),
    )
}

/// The line of an alert.
pub fn alert_line(a: &Alert) -> String {
    format!(
        "t={:>7.1} ALERT sys={} {} {}",
        a.t_s,
        a.system_id,
        a.severity.name(),
        a.text
    )
}
