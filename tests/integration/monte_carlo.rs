//! The propagated covariance against a Monte Carlo scatter: 20 000 draws of the observations
//! (and parameters) perturbed by their σ, each georeferenced by the full model and projected to
//! UTM; the sample σ per grid axis must agree with the propagated σ within 3 % (the sampling
//! error of a σ from 20 000 draws is 0.5 %).

use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, StandardNormal};
use rigor::frames::{Vec3, geodetic_to_ecef, r_lgf_to_ecef, utm::UtmZone};
use rigor::georef::output::OutputFrame;
use rigor::sensor::{Sensor, body_to_ecef};

use super::common::{constant_trajectory, single_pulse};

const DRAWS: usize = 20_000;

const SENSOR: &str = "[scanner]\nangle_factor = 2.0\nrange_offset_m = 0.02\nscan_angle_offset_deg = 0.003\nscan_angle_scale = 4e-5\n[mounting]\nboresight_deg = [0.03, -0.02, 0.08]\nlever_arm_m = [0.25, -0.15, -0.9]\n[stochastic]\nrange_m = 0.02\nrange_ppm = 10.0\nscan_angle_deg = 0.003\nposition_m = [0.04, 0.05, 0.07]\nattitude_deg = [0.004, 0.005, 0.015]\n";
const PARAMS: &str = "boresight_deg = [0.002, 0.003, 0.006]\nlever_arm_m = [0.01, 0.015, 0.02]\nrange_offset_m = 0.01\nscan_angle_offset_deg = 0.001\nscan_angle_scale = 2e-5\n";

fn check(sensor: &Sensor, scan_deg: f64, heading_deg: f64) {
    let (lat, lon, h) = (48.2f64.to_radians(), 11.3f64.to_radians(), 2000.0);
    let (roll, pitch, heading) = (
        1.2f64.to_radians(),
        -0.7f64.to_radians(),
        heading_deg.to_radians(),
    );
    let trajectory = constant_trajectory([48.2, 11.3, h, 1.2, -0.7, heading_deg]);
    let range = 2000.0 / (2.0 * scan_deg.to_radians()).cos();
    let g = single_pulse(sensor, &trajectory, range, scan_deg);
    let frame = OutputFrame::Utm(UtmZone::containing(lat, lon));
    let (_, propagated) = frame.project_with_sigma(&g);

    let st = &sensor.stochastic;
    let with_params = sensor.stochastic.lever_arm[0] > 0.0;
    let mut rng = StdRng::seed_from_u64(1000 * scan_deg as u64 + 10 * with_params as u64 + 7);
    let mut z = || -> f64 { StandardNormal.sample(&mut rng) };
    let x_ref = geodetic_to_ecef(lat, lon, h);
    let r_l = r_lgf_to_ecef(lat, lon);
    let mut draws = Vec::with_capacity(DRAWS);
    for _ in 0..DRAWS {
        let mut s = sensor.clone();
        s.range_offset += st.range_offset * z();
        s.scan_angle_offset += st.scan_angle_offset * z();
        s.scan_angle_scale += st.scan_angle_scale * z();
        for i in 0..3 {
            s.boresight[i] += st.boresight[i] * z();
            s.lever_arm[i] += st.lever_arm[i] * z();
        }
        let d_ned = Vec3::new(
            st.position[0] * z(),
            st.position[1] * z(),
            st.position[2] * z(),
        );
        let ang = [
            lat,
            lon,
            roll + st.attitude[0] * z(),
            pitch + st.attitude[1] * z(),
            heading + st.attitude[2] * z(),
        ];
        let scan = (scan_deg.to_radians()) + st.scan_angle * z();
        let r = range + st.sigma_range(range) * z();
        let v = s.model().body_vector(r, scan);
        let x = x_ref + r_l * d_ned + body_to_ecef(v, &ang.map(f64::sin), &ang.map(f64::cos));
        let p = frame.project(x.into());
        draws.push(p);
    }
    let mean: Vec<f64> = (0..3)
        .map(|i| draws.iter().map(|p| p[i]).sum::<f64>() / DRAWS as f64)
        .collect();
    for (i, &m) in mean.iter().enumerate() {
        let ss: f64 = draws.iter().map(|p| (p[i] - m).powi(2)).sum();
        let mc = (ss / (DRAWS - 1) as f64).sqrt();
        let rel = (propagated.sigma[i] - mc).abs() / mc;
        println!(
            "scan {scan_deg:>5.1}°, heading {heading_deg}°, axis {i}: propagated {:.5} m, Monte Carlo {mc:.5} m ({:+.2} %)",
            propagated.sigma[i],
            100.0 * (propagated.sigma[i] - mc) / mc
        );
        assert!(
            rel < 0.03,
            "axis {i}: propagated {} vs Monte Carlo {mc}",
            propagated.sigma[i]
        );
    }
}

#[test]
fn propagated_sigma_matches_monte_carlo_within_3_percent() {
    let without = Sensor::from_toml(SENSOR).unwrap();
    let with = Sensor::from_toml(&format!("{SENSOR}{PARAMS}")).unwrap();
    assert!(with.stochastic.lever_arm[2] > 0.0);
    for sensor in [&without, &with] {
        // Nadir and the swath edge (recorded 15° = 30° beam with the mirror's k = 2).
        for scan in [0.0, 15.0] {
            check(sensor, scan, 63.0);
        }
    }
}
