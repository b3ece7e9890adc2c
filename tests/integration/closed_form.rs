//! A strip whose geometry is known in closed form: constant attitude over a flat ellipsoidal
//! surface (h = 0), nadir and off-nadir beams, every calibration value non-zero, a wander angle
//! in the SBET. The expected points come from textbook direction-cosine matrices and an exact
//! ray–ellipsoid intersection, not from rigor's rotation chain.

use nalgebra::{Matrix3, Vector3};
use rigor::frames::{WGS84_A, WGS84_F, ecef_to_geodetic};
use rigor::georef::{GeorefPoint, georeference_par};
use rigor::observations::Pulse;
use rigor::sensor::Sensor;
use rigor::trajectory::Trajectory;

use rigor::simulate::flat::FlatLine;

use super::common::{line, reference_ecef, write_binary, write_sbet};

/// Body-to-NED direction-cosine matrix for roll φ, pitch θ, yaw ψ (aerospace 3-2-1).
fn dcm(phi: f64, theta: f64, psi: f64) -> Matrix3<f64> {
    let (sf, cf) = phi.sin_cos();
    let (st, ct) = theta.sin_cos();
    let (sp, cp) = psi.sin_cos();
    Matrix3::new(
        ct * cp,
        -cf * sp + sf * st * cp,
        sf * sp + cf * st * cp,
        ct * sp,
        cf * cp + sf * st * sp,
        -sf * cp + cf * st * sp,
        -st,
        sf * ct,
        cf * ct,
    )
}

/// NED-to-ECEF (textbook).
fn ned_to_ecef(lat: f64, lon: f64) -> Matrix3<f64> {
    let (sp, cp) = lat.sin_cos();
    let (sl, cl) = lon.sin_cos();
    Matrix3::new(
        -sp * cl,
        -sl,
        -cp * cl,
        -sp * sl,
        cl,
        -cp * sl,
        cp,
        0.0,
        -sp,
    )
}

/// Distance along unit `d` from `o` to the WGS84 ellipsoid (nearest intersection).
fn ray_to_ellipsoid(o: Vector3<f64>, d: Vector3<f64>) -> f64 {
    let b = WGS84_A * (1.0 - WGS84_F);
    let w = Vector3::new(1.0 / WGS84_A, 1.0 / WGS84_A, 1.0 / b);
    let (os, ds) = (o.component_mul(&w), d.component_mul(&w));
    let (qa, qb, qc) = (ds.dot(&ds), 2.0 * os.dot(&ds), os.dot(&os) - 1.0);
    (-qb - (qb * qb - 4.0 * qa * qc).sqrt()) / (2.0 * qa)
}

const SENSOR: &str = r#"
[scanner]
angle_factor = 2.0
range_offset_m = 0.047
scan_angle_offset_deg = 0.0041
scan_angle_scale = 3.1e-5
[mounting]
boresight_deg = [0.021, -0.034, 0.152]
lever_arm_m = [0.41, -0.27, -1.18]
"#;

#[test]
fn georeference_matches_closed_form_to_a_tenth_of_a_millimetre() {
    let dir = tempfile::tempdir().unwrap();
    let line = FlatLine {
        wander: 17f64.to_radians(),
        roll: 0.6f64.to_radians(),
        pitch: -0.4f64.to_radians(),
        ..line(47.3, 8.5, 1500.0, 34f64.to_radians(), 302_400.0, 4.0)
    };
    let sbet = dir.path().join("line.out");
    let epochs = write_sbet(&line, &sbet);

    let sensor = Sensor::from_toml(SENSOR).unwrap();
    let k = sensor.angle_factor;
    let [ex, ey, ez] = sensor.boresight;
    let lever = Vector3::from(sensor.lever_arm);

    // Pulses at arbitrary times between epochs; recorded angles sweep ±10° through nadir.
    let n = 20_001;
    let mut pulses = Vec::with_capacity(n);
    let mut expected = Vec::with_capacity(n);
    for i in 0..n {
        let t = line.t0 + 0.001 + i as f64 * (3.99 / n as f64);
        let recorded = if i % 7 == 0 {
            0.0
        } else {
            10.0 * ((i as f64) * 0.0131).sin()
        };
        let theta = k
            * ((1.0 + sensor.scan_angle_scale) * recorded.to_radians() + sensor.scan_angle_offset);
        let x_ref = reference_ecef(&epochs, line.height, t);
        let (lat, lon, _) = ecef_to_geodetic(&x_ref);
        let r_all =
            ned_to_ecef(lat, lon) * dcm(line.roll, line.pitch, line.heading) * dcm(ex, ey, ez);
        let origin = x_ref - r_all * lever;
        let dir = r_all * Vector3::new(0.0, -theta.sin(), theta.cos());
        let range = ray_to_ellipsoid(origin, dir);
        expected.push(origin + range * dir);
        pulses.push(Pulse {
            time: t,
            range: range - sensor.range_offset,
            scan_angle_deg: recorded,
            along_track_deg: 0.0,
            return_number: 1,
            number_of_returns: 1,
            intensity: 100,
        });
    }

    // Through the binary file and the SBET reader (wander applied), then the kernel.
    let obs = dir.path().join("line.obs");
    write_binary(&obs, &pulses);
    let trajectory = Trajectory::load(&sbet, None, None).unwrap();
    let mut read = Vec::new();
    let mut reader = rigor::observations::ObservationReader::open(&obs).unwrap();
    while reader.read_chunk(&mut read, 4096).unwrap() > 0 {}
    let mut out = vec![GeorefPoint::default(); n];
    let outside = georeference_par(
        &sensor.model(),
        None,
        &trajectory.interpolator(),
        &read,
        &mut out,
    );
    assert_eq!(outside, 0);

    let (mut max, mut max_h, mut sum2) = (0.0f64, 0.0f64, 0.0);
    for (g, e) in out.iter().zip(&expected) {
        let err = (Vector3::from(g.ecef) - e).norm();
        max = max.max(err);
        sum2 += err * err;
        max_h = max_h.max(ecef_to_geodetic(&Vector3::from(g.ecef)).2.abs());
    }
    println!(
        "closed form: max {:.3} µm, rms {:.3} µm, max |h| {:.3} µm over {n} pulses",
        max * 1e6,
        (sum2 / n as f64).sqrt() * 1e6,
        max_h * 1e6
    );
    assert!(max < 1e-4, "max error {max} m");
    assert!(max_h < 1e-4, "max height off the ellipsoid {max_h} m");
}
