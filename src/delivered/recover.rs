//! The inverse model of MODEL.md §8: a delivered point and the pose at its time give back the
//! observations (r_obs, Θ_obs, ψ) that the forward model of §3 turns into exactly that point.

use crate::frames::{Mat3, Vec3, lgf_to_ecef_from_trig};
use crate::observations::Pulse;
use crate::sensor::{RecoveredBeam, SensorModel};
use crate::trajectory::Pose;
use crate::uncertainty::jacobian::body_to_ned;

/// R_LGF^ECEF · R_IBF^LGF at a pose: IMU body axes to ECEF.
#[inline]
pub fn body_to_ecef_matrix(pose: &Pose) -> Mat3 {
    let l = lgf_to_ecef_from_trig(pose.sin[0], pose.cos[0], pose.sin[1], pose.cos[1]);
    let b = body_to_ned(
        [pose.sin[2], pose.sin[3], pose.sin[4]],
        [pose.cos[2], pose.cos[3], pose.cos[4]],
    );
    l * b
}

/// The observations of the point at `ecef` seen from `pose`: v = R_SBF^IBFᵀ R_IBF^LGFᵀ
/// R_LGF^ECEFᵀ (X_P − X_ref) + X_ref^SBF, then r, ψ, θ and the calibration inverted.
#[inline]
pub fn recover(model: &SensorModel, pose: &Pose, ecef: [f64; 3]) -> RecoveredBeam {
    let d = Vec3::from(ecef) - Vec3::from(pose.ecef);
    model.observations_of(body_to_ecef_matrix(pose).transpose() * d)
}

/// The raw record the recovered observations stand for, at trajectory time `time`.
#[inline]
pub fn pulse_of(beam: &RecoveredBeam, time: f64, returns: (u8, u8), intensity: u16) -> Pulse {
    Pulse {
        time,
        range: beam.range_obs,
        scan_angle_deg: beam.scan_angle_obs.to_degrees(),
        along_track_deg: beam.along_track.to_degrees(),
        return_number: returns.0,
        number_of_returns: returns.1,
        intensity,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frames::geodetic_to_ecef;
    use crate::georef::cpu::georeference_pulse;
    use crate::sensor::Sensor;
    use proptest::prelude::*;

    fn pose(lat: f64, lon: f64, h: f64, roll: f64, pitch: f64, heading: f64) -> Pose {
        let a = [lat, lon, roll, pitch, heading];
        Pose {
            ecef: geodetic_to_ecef(lat, lon, h).into(),
            lat,
            lon,
            height: h,
            roll,
            pitch,
            heading,
            sin: a.map(f64::sin),
            cos: a.map(f64::cos),
        }
    }

    fn sensor(k: f64, bore: [f64; 3], lever: [f64; 3], dr: f64, dt: f64, ds: f64) -> Sensor {
        Sensor::from_toml(&format!(
            "[scanner]\nangle_factor = {k}\nrange_offset_m = {dr}\nscan_angle_offset_deg = {dt}\nscan_angle_scale = {ds}\n[mounting]\nboresight_deg = {bore:?}\nlever_arm_m = {lever:?}\n[limits]\nmax_lever_arm_m = 10.0\n"
        ))
        .unwrap()
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]
        /// Forward (MODEL.md §3 with ψ), inverse (§8), forward again: the same point within
        /// 0.1 mm, and the same observations, over random poses, mountings and beams.
        #[test]
        fn recover_then_georeference_is_the_identity(
            lat in -80.0f64..80.0, lon in -180.0f64..180.0, h in -100.0f64..9000.0,
            roll in -25.0f64..25.0, pitch in -15.0f64..15.0, heading in 0.0f64..360.0,
            k in prop::sample::select(vec![1.0f64, 2.0]),
            bx in -3.0f64..3.0, by in -3.0f64..3.0, bz in -3.0f64..3.0,
            lx in -3.0f64..3.0, ly in -3.0f64..3.0, lz in -3.0f64..3.0,
            dr in -0.5f64..0.5, dt in -0.05f64..0.05, ds in -1e-3f64..1e-3,
            range in 5.0f64..8000.0, scan in -35.0f64..35.0, along in -10.0f64..10.0,
        ) {
            let s = sensor(k, [bx, by, bz], [lx, ly, lz], dr, dt, ds);
            let m = s.model();
            let p = pose(lat.to_radians(), lon.to_radians(), h, roll.to_radians(),
                pitch.to_radians(), heading.to_radians());
            let pulse = Pulse {
                time: 0.0,
                range,
                scan_angle_deg: scan,
                along_track_deg: along,
                ..Pulse::default()
            };
            let x = georeference_pulse(&m, &p, &pulse).ecef;
            let back = recover(&m, &p, x);
            let again = georeference_pulse(&m, &p, &pulse_of(&back, 0.0, (1, 1), 0)).ecef;
            let err = (Vec3::from(again) - Vec3::from(x)).norm();
            prop_assert!(err < 1e-4, "point moved {err} m");
            prop_assert!((back.range_obs - range).abs() < 1e-6, "range {} vs {range}", back.range_obs);
            prop_assert!((back.scan_angle_obs.to_degrees() - scan).abs() < 1e-8);
            prop_assert!((back.along_track.to_degrees() - along).abs() < 1e-8);
        }
    }

    /// A line scanner's point gives ψ = 0; a boresight the points were not made with shows as
    /// a systematic ψ: with E_Y wrong by b (no lever arm), v = R_Y(b)·(0, −r sin θ, r cos θ),
    /// so ψ = asin(−sin b · cos θ).
    #[test]
    fn a_wrong_boresight_shows_as_along_track_angle() {
        let made = sensor(2.0, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], 0.0, 0.0, 0.0);
        let p = pose(0.8, 0.15, 1200.0, 0.01, -0.02, 1.1);
        let pulse = Pulse {
            range: 1180.0,
            scan_angle_deg: 7.5,
            ..Pulse::default()
        };
        let x = georeference_pulse(&made.model(), &p, &pulse).ecef;
        assert!(recover(&made.model(), &p, x).along_track.abs() < 1e-12);
        let b = 0.05f64.to_radians();
        let wrong = sensor(2.0, [0.0, 0.05, 0.0], [0.0, 0.0, 0.0], 0.0, 0.0, 0.0);
        let psi = recover(&wrong.model(), &p, x).along_track;
        let want = (-b.sin() * 15f64.to_radians().cos()).asin();
        assert!((psi - want).abs() < 1e-12, "ψ = {psi} rad, want {want}");
    }
}
