//! The worked single pulses of shared/spec/EXAMPLES.md (computed there by an independent f64
//! implementation with complex-step Jacobians and PROJ): coordinates within 0.1 mm, σ within
//! 1e-4 relative (the printed values are rounded to 10 µm, which the tolerance allows for).

use rigor::frames::{Vec3, ecef_to_enu_rotation, ecef_to_geodetic, utm::UtmZone};
use rigor::georef::output::OutputFrame;
use rigor::sensor::Sensor;

use super::common::{constant_trajectory, single_pulse};

struct Example {
    name: &'static str,
    pose: [f64; 6], // lat, lon (°), h (m), roll, pitch, heading (°)
    scan_deg: f64,
    range: f64,
    sensor: &'static str,
    ecef: [f64; 3],
    geodetic: [f64; 3],
    sigma_enu: [f64; 3],
    zone: (u8, bool),
    grid: [f64; 3],
    sigma_grid: [f64; 3],
}

const AB: &str = "[scanner]\nangle_factor = 2.0\n[stochastic]\nrange_m = 0.03\nrange_ppm = 0.0\nscan_angle_deg = 0.003\nposition_m = [0.04, 0.045, 0.07]\nattitude_deg = [0.004, 0.006, 0.015]\n";
const C: &str = "[scanner]\nangle_factor = 2.0\nrange_offset_m = 0.03\nscan_angle_offset_deg = 0.002\nscan_angle_scale = 5e-05\n[mounting]\nboresight_deg = [0.05, -0.03, 0.1]\nlever_arm_m = [0.3, -0.2, -1.1]\n[stochastic]\nrange_m = 0.02\nrange_ppm = 20.0\nscan_angle_deg = 0.0025\nposition_m = [0.03, 0.035, 0.06]\nattitude_deg = [0.004, 0.0045, 0.012]\nboresight_deg = [0.001, 0.001, 0.002]\nlever_arm_m = [0.01, 0.01, 0.02]\n";
const D: &str = "[scanner]\nangle_factor = 1.0\n[mounting]\nboresight_deg = [-0.02, 0.04, -0.08]\nlever_arm_m = [-0.1, 0.05, -0.8]\n[stochastic]\nrange_m = 0.025\nrange_ppm = 0.0\nscan_angle_deg = 0.002\nposition_m = [0.02, 0.02, 0.04]\nattitude_deg = [0.003, 0.003, 0.008]\n";

const EXAMPLES: [Example; 4] = [
    Example {
        name: "A",
        pose: [45.0, 9.0, 1500.0, 0.0, 0.0, 0.0],
        scan_deg: 0.0,
        range: 1500.0,
        sensor: AB,
        ecef: [4461971.8386, 706706.9124, 4487348.4089],
        geodetic: [45.000000000, 9.000000000, 0.0],
        sigma_enu: [0.19408, 0.16209, 0.07616],
        zone: (32, true),
        grid: [500000.0000, 4982950.4002, 0.0],
        sigma_grid: [0.19400, 0.16203, 0.07616],
    },
    Example {
        name: "B",
        pose: [45.0, 9.0, 1500.0, 0.0, 0.0, 0.0],
        scan_deg: 8.0,
        range: 1552.9,
        sensor: AB,
        ecef: [4462043.8665, 706284.9477, 4487353.5401],
        geodetic: [44.999999871, 8.994571288, 7.2711],
        sigma_enu: [0.19336, 0.19645, 0.09293],
        zone: (32, true),
        grid: [499572.1345, 4982950.4002, 7.2711],
        sigma_grid: [0.19328, 0.19637, 0.09293],
    },
    Example {
        name: "C",
        pose: [52.3, 7.4, 1234.5, 2.1, -1.3, 37.0],
        scan_deg: -7.25,
        range: 1180.25,
        sensor: C,
        ecef: [3876209.7029, 503618.3704, 5023243.2865],
        geodetic: [52.298436114, 7.402712844, 80.7459],
        sigma_enu: [0.12954, 0.11917, 0.08144],
        zone: (32, true),
        grid: [391079.5948, 5795433.3479, 80.7459],
        sigma_grid: [0.12906, 0.11962, 0.08144],
    },
    Example {
        name: "D",
        pose: [-33.9, 151.2, 800.0, -3.0, 2.0, 200.0],
        scan_deg: 15.0,
        range: 830.0,
        sensor: D,
        ecef: [-4643968.4122, 2552869.6960, -3537309.8482],
        geodetic: [-33.900774591, 151.201644221, -12.2139],
        sigma_enu: [0.05566, 0.05241, 0.04814],
        zone: (56, false),
        grid: [333722.4918, 6247390.1009, -12.2139],
        sigma_grid: [0.05566, 0.05241, 0.04814],
    },
];

fn close_rel(got: [f64; 3], want: [f64; 3], what: &str, name: &str) {
    for i in 0..3 {
        let rel = (got[i] - want[i]).abs() / want[i];
        assert!(
            rel < 1e-4,
            "{name} {what}[{i}]: {} vs {} ({rel:e})",
            got[i],
            want[i]
        );
    }
}

#[test]
fn worked_examples_match_to_a_tenth_of_a_millimetre_and_1e_4_in_sigma() {
    for ex in &EXAMPLES {
        let sensor = Sensor::from_toml(ex.sensor).unwrap();
        let trajectory = constant_trajectory(ex.pose);
        let g = single_pulse(&sensor, &trajectory, ex.range, ex.scan_deg);
        let x = Vec3::from(g.ecef);
        let err = (x - Vec3::from(ex.ecef)).norm();
        assert!(err < 1e-4, "{}: ECEF off by {err} m", ex.name);

        let (lat, lon, h) = ecef_to_geodetic(&x);
        assert!(
            (lat.to_degrees() - ex.geodetic[0]).abs() < 2e-9,
            "{} lat",
            ex.name
        );
        assert!(
            (lon.to_degrees() - ex.geodetic[1]).abs() < 2e-9,
            "{} lon",
            ex.name
        );
        assert!((h - ex.geodetic[2]).abs() < 1e-4, "{} h {h}", ex.name);

        let r = ecef_to_enu_rotation(lat, lon);
        let c = r * g.covariance() * r.transpose();
        close_rel(
            [c.m11.sqrt(), c.m22.sqrt(), c.m33.sqrt()],
            ex.sigma_enu,
            "σ ENU",
            ex.name,
        );

        let frame = OutputFrame::Utm(UtmZone::new(ex.zone.0, ex.zone.1).unwrap());
        let (xyz, s) = frame.project_with_sigma(&g);
        for (i, (got, want)) in xyz.iter().zip(ex.grid).enumerate() {
            assert!(
                (got - want).abs() < 1e-4,
                "{} grid[{i}] {got} vs {want}",
                ex.name
            );
        }
        close_rel(s.sigma, ex.sigma_grid, "σ grid", ex.name);
        let thu = 1.7308 * (ex.sigma_grid[0].powi(2) + ex.sigma_grid[1].powi(2)).sqrt();
        assert!(
            (s.total_thu - thu).abs() / thu < 1e-4
                && (s.total_tvu - 1.96 * ex.sigma_grid[2]).abs() < 1e-5
        );
    }
}
