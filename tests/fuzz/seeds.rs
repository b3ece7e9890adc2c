//! Writes the seed corpus `fixtures/fuzz/<target>/` (`-- --make-seeds`): small valid files of
//! each format, made with rigor's own writers (binary) or by hand (text), a few kB each.

use std::path::Path;

use rigor::io::las::{ExtraDim, LasOptions, LasPoint, LasWriter};
use rigor::observations::{Pulse, binary::BinaryWriter};
use rigor::trajectory::{sbet, smrmsg};

const UTM32N_WKT: &str = r#"PROJCS["WGS 84 / UTM zone 32N",GEOGCS["WGS 84",DATUM["WGS_1984",SPHEROID["WGS 84",6378137,298.257223563]],PRIMEM["Greenwich",0],UNIT["degree",0.0174532925199433]],PROJECTION["Transverse_Mercator"],PARAMETER["latitude_of_origin",0],PARAMETER["central_meridian",9],PARAMETER["scale_factor",0.9996],PARAMETER["false_easting",500000],PARAMETER["false_northing",0],UNIT["metre",1],AUTHORITY["EPSG","32632"]]"#;

pub fn write_all(root: &Path) {
    let dir = |name: &str| {
        let d = root.join(name);
        std::fs::create_dir_all(&d).expect("fixtures/fuzz");
        d
    };
    // Five SBET epochs at 1 s, 45° N 9° E, 1000 m, heading 350° → 358°.
    let epochs = 0..5;
    sbet::write(
        &dir("sbet").join("five_epochs.out"),
        epochs.clone().map(|i| {
            let f = i as f64;
            sbet::SbetRecord::from_values([
                1000.0 + f,
                45f64.to_radians() + f * 1e-6,
                9f64.to_radians(),
                1000.0 + f,
                60.0,
                0.0,
                0.0,
                0.01 * f,
                -0.02,
                (350.0 + 2.0 * f).to_radians(),
                0.0,
                0.0,
                0.0,
                9.8,
                0.0,
                0.0,
                0.0,
            ])
        }),
    )
    .expect("SBET seed");
    smrmsg::write(
        &dir("smrmsg").join("five_epochs.smrmsg"),
        epochs.map(|i| {
            let f = i as f64;
            smrmsg::SmrmsgRecord::from_values([
                1000.0 + f,
                0.03,
                0.03,
                0.05,
                0.01,
                0.01,
                0.02,
                0.3,
                0.3,
                0.8,
            ])
        }),
    )
    .expect("smrmsg seed");

    let pulses: Vec<Pulse> = (0..12)
        .map(|i| Pulse {
            time: 1000.0 + i as f64 * 0.25,
            range: 1000.0 + i as f64,
            scan_angle_deg: -15.0 + 2.5 * i as f64,
            along_track_deg: 0.0,
            return_number: 1 + (i % 2) as u8,
            number_of_returns: 2,
            intensity: 100 * i as u16,
        })
        .collect();
    let mut w = BinaryWriter::create(&dir("obs").join("twelve_pulses.obs")).expect("obs seed");
    w.write(&pulses).expect("obs seed");
    w.finish().expect("obs seed");

    // The first 20 records of PDAL's sample.csd, its record count set to match.
    let csd = std::fs::read(root.join("../optech/sample.csd")).expect("fixtures/optech/sample.csd");
    let header = u16::from_le_bytes([csd[104], csd[105]]) as usize;
    let mut small = csd[..header + 20 * 69].to_vec();
    small[124..128].copy_from_slice(&20u32.to_le_bytes());
    std::fs::write(dir("csd").join("sample_20_records.csd"), small).expect("CSD seed");

    for (name, wkt) in [
        ("ten_points_utm32n.las", UTM32N_WKT),
        ("ten_points_utm32n.laz", UTM32N_WKT),
    ] {
        let options = LasOptions {
            crs_wkt: wkt.to_string(),
            offset: [500_000.0, 4_980_000.0, 0.0],
            extra_dims: vec![
                ExtraDim::new("sigma_h", "horizontal 1-sigma (m)"),
                ExtraDim::new("sigma_v", "vertical 1-sigma (m)"),
            ],
            ..LasOptions::default()
        };
        let mut w = LasWriter::create(&dir("las").join(name), options).expect("LAS seed");
        for i in 0..10 {
            let p = LasPoint {
                x: 500_010.0 + i as f64,
                y: 4_980_020.0 - i as f64,
                z: 100.0 + 0.1 * i as f64,
                gps_time: 1000.0 + i as f64 * 0.001,
                intensity: 10 * i as u16,
                return_number: 1,
                number_of_returns: 1,
                scan_angle_deg: -3.0 + i as f32,
                point_source_id: 1,
                classification: 1,
            };
            w.write(&p, &[0.05, 0.08]).expect("LAS seed");
        }
        w.finish().expect("LAS seed");
    }
    std::fs::copy(
        root.join("../las_crs/user_defined_utm11n.las"),
        dir("las").join("geotiff_keys_utm11n.las"),
    )
    .expect("GeoTIFF LAS seed");

    let csv = dir("csv");
    let text = |name: &str, body: &str| std::fs::write(csv.join(name), body).expect("CSV seed");
    text(
        "trajectory.csv",
        "# a CSV trajectory\ntime,latitude,longitude,height,roll,pitch,heading,sigma_north,sigma_east,sigma_down,sigma_roll,sigma_pitch,sigma_heading\n\
         1000,45,9,1000,0.5,-1,350,0.03,0.03,0.05,0.005,0.005,0.01\n\
         1001,45.0001,9,1001,0.6,-1,352,0.03,0.03,0.05,0.005,0.005,0.01\n\
         1002,45.0002,9,1002,0.7,-1,354,0.03,0.03,0.05,0.005,0.005,0.01\n",
    );
    text(
        "observations.csv",
        "time,range,scan_angle,return_number,number_of_returns,intensity\n\
         1000.0,1000.5,-15,1,2,100\n1000.25,1001.5,-12.5,2,2,200\n1000.5,1002.5,-10,1,1,300\n",
    );
    text(
        "range_targets.csv",
        "target_id,true_distance_m,measured_range_m\nT1,50.000,50.031\nT2,100.000,100.029\nT3,150.000,150.032\n",
    );
    text(
        "scanner_angles.csv",
        "true_angle_deg,measured_angle_deg\n-20,-20.004\n-10,-10.002\n0,0.001\n10,10.003\n20,20.004\n",
    );
    text(
        "control_points.csv",
        "id,x,y,z,sigma_z\nGCP1,500010.0,4980020.0,100.05,0.02\nGCP2,500015.0,4980015.0,100.55,0.02\n",
    );
    text(
        "control_outlines.csv",
        "id,x,y\nroof1,500000.0,4980000.0\nroof1,500020.0,4980000.0\nroof1,500020.0,4980015.0\nroof1,500000.0,4980015.0\n",
    );
    text(
        "control_planes.csv",
        "id,nx,ny,nz,d,sigma_d\nroof1,0,0,1,-100.0,0.02\nwall2,1,0,0,-500010.0,0.03\n",
    );

    let toml = dir("toml");
    let text = |name: &str, body: &str| std::fs::write(toml.join(name), body).expect("TOML seed");
    text(
        "sensor.toml",
        "[scanner]\nangle_factor = 2.0\nrange_offset_m = 0.03\nscan_angle_offset_deg = 0.002\nscan_angle_scale = 5e-05\n\
         [mounting]\nboresight_deg = [0.05, -0.03, 0.1]\nlever_arm_m = [0.3, -0.2, -1.1]\n\
         [stochastic]\nrange_m = 0.02\nrange_ppm = 20.0\nscan_angle_deg = 0.0025\nposition_m = [0.03, 0.035, 0.06]\n\
         attitude_deg = [0.004, 0.0045, 0.012]\nboresight_deg = [0.001, 0.001, 0.002]\nlever_arm_m = [0.01, 0.01, 0.02]\n",
    );
    text(
        "project.toml",
        "sensor = \"s.toml\"\ncrs = \"utm\"\n[[strip]]\nname = \"L01\"\ntrajectory = \"t1.out\"\nobservations = \"L01.obs\"\n\
         [[strip]]\nname = \"L02\"\ntrajectory = \"t2\"\npoints = \"del/L02.laz\"\ngps_week = 2291\n[output]\ndir = \"res\"\n",
    );
    std::fs::copy(root.join("../sim.toml"), toml.join("sim.toml")).expect("sim.toml seed");
    text(
        "planes.json",
        "{\"tie_planes\":[{\"id\":1,\"slope_deg\":12.5,\"members\":[{\"strip\":\"L01\",\"indices\":[1,5,9]},\
         {\"strip\":\"L02\",\"indices\":[2,3]}]}],\"warnings\":[\"one\"]}\n",
    );

    // `tpu` seeds: the twelve pulses georeferenced on the SBET seed with the sensor seed (the
    // companions `tpu` cases run with), in UTM 32N, as LAS and LAZ with σ.
    for ext in ["las", "laz"] {
        let job = rigor::georef::GeorefJob {
            trajectory: Some(root.join("sbet/five_epochs.out")),
            sensor: Some(root.join("toml/sensor.toml")),
            ..rigor::georef::GeorefJob::new(
                root.join("obs/twelve_pulses.obs"),
                "utm:32N".parse().expect("CRS"),
                dir("tpu").join(format!("twelve_points.{ext}")),
            )
        };
        rigor::georef::run(&job, &|_, _| {}).expect("tpu seed");
    }

    block_seeds(&dir("block"), &dir("block_parts"));
}

/// The smallest simulated block `planes` and `adjust` find a tie plane in: two strips of 8 000
/// pulses, 60 m long at 150 m above ground, over a flat disc and six roofs. `block_parts/` holds
/// what every `block` case runs with (strip L01 as delivered LAZ, both trajectories, the
/// nominal sensor file); the seeds are strip L02 as delivered LAS and LAZ (no σ: `planes`
/// propagates it).
const TINY_BLOCK: &str = "seed = 3\n[site]\nsize_m = [160.0, 160.0]\n\
    [scene]\nbuildings = 6\ntrees = 0\nramps = 0\nembankments = 0\nflat_radius_m = 40.0\n\
    [flight]\nstrips = 2\ncross_strips = 0\nsecond_height_strips = 0\nside_overlap = 0.6\n\
    length_m = 60.0\nheight_agl_m = 150.0\nspeed_m_s = 30.0\ntrajectory_rate_hz = 50.0\n\
    [scanner]\npulse_rate_hz = 4000.0\nfov_deg = 20.0\nmax_returns = 1\n";

fn block_seeds(seeds: &Path, parts: &Path) {
    let sim_dir = tempfile::tempdir().expect("a temporary folder");
    let config = rigor::simulate::SimConfig::from_toml(TINY_BLOCK).expect("the tiny block");
    let sim = rigor::simulate::Simulation::new(config).expect("the tiny block");
    let summary =
        rigor::simulate::write_block(&sim, sim_dir.path(), &|_, _, _| {}).expect("the tiny block");
    let sensor = sim_dir.path().join("sensor.toml");
    std::fs::copy(&sensor, parts.join("sensor.toml")).expect("block sensor");
    for (i, s) in summary.strips.iter().enumerate() {
        std::fs::copy(&s.trajectory, parts.join(format!("{}.out", s.name))).expect("SBET");
        let outputs = match i {
            0 => vec![parts.join("L01.laz")],
            _ => vec![seeds.join("L02.las"), seeds.join("L02.laz")],
        };
        for output in outputs {
            let job = rigor::georef::GeorefJob {
                trajectory: Some(s.trajectory.clone()),
                sensor: Some(sensor.clone()),
                strip_id: (i + 1) as u16,
                uncertainty: false,
                ..rigor::georef::GeorefJob::new(s.observations.clone(), summary.crs.clone(), output)
            };
            rigor::georef::run(&job, &|_, _| {}).expect("block seed");
        }
    }
}
