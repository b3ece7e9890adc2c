//! Readers on hostile inputs, through the CLI as a user meets them: devices, pipes and
//! directories refused by name (exit 2, quickly, nothing written), text that is not UTF-8 named
//! once with its line, a byte-order mark accepted, each OS error said once.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

use rigor::observations::ObservationReader;

use super::common::rigor_bin;

fn fixture(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures/fuzz")
        .join(rel)
}

/// `rigor georef` on the valid seed inputs, with `swap` replacing one option's value.
fn georef(dir: &Path, swap: (&str, &Path)) -> (Output, Duration, PathBuf) {
    let out = dir.join("out.las");
    let inputs = [
        ("--trajectory", fixture("sbet/five_epochs.out")),
        ("--observations", fixture("obs/twelve_pulses.obs")),
        ("--sensor", fixture("toml/sensor.toml")),
    ];
    let mut cmd = Command::new(rigor_bin());
    cmd.arg("georef").args(["--crs", "utm", "-o"]).arg(&out);
    for (option, path) in &inputs {
        cmd.arg(option)
            .arg(if *option == swap.0 { swap.1 } else { path });
    }
    let start = Instant::now();
    let o = cmd.output().expect("rigor runs");
    (o, start.elapsed(), out)
}

/// Exit 2, within seconds, no output, and a message that names `path` and says `what`.
fn refused(dir: &Path, option: &str, path: &Path, what: &str) -> String {
    let (o, took, out) = georef(dir, (option, path));
    let err = String::from_utf8_lossy(&o.stderr).to_string();
    assert_eq!(
        o.status.code(),
        Some(2),
        "{option} {}: {err}",
        path.display()
    );
    assert!(took < Duration::from_secs(20), "{option}: took {took:?}");
    assert!(!out.exists(), "{option}: an output was written");
    assert!(
        err.contains(&path.display().to_string()) && err.contains(what),
        "{option} {}: {err}",
        path.display()
    );
    err
}

#[test]
fn devices_pipes_and_directories_are_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let zero = Path::new("/dev/zero");
    refused(dir.path(), "--observations", zero, "is not a regular file");
    refused(dir.path(), "--trajectory", zero, "is not a regular file");
    // A text input may be a pipe, read up to a cap.
    refused(dir.path(), "--sensor", zero, "larger than 16 MiB");
    refused(dir.path(), "--trajectory", dir.path(), "is a directory");
    refused(dir.path(), "--observations", dir.path(), "is a directory");
    refused(dir.path(), "--sensor", dir.path(), "is a directory");

    // A FIFO with no writer: refused at once, not waited on.
    let fifo = dir.path().join("obs.fifo");
    let status = Command::new("mkfifo").arg(&fifo).status().expect("mkfifo");
    assert!(status.success());
    refused(dir.path(), "--observations", &fifo, "is not a regular file");
    let traj = dir.path().join("traj.fifo");
    assert!(
        Command::new("mkfifo")
            .arg(&traj)
            .status()
            .unwrap()
            .success()
    );
    refused(dir.path(), "--trajectory", &traj, "is not a regular file");
}

#[test]
fn os_errors_are_said_once() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("missing.out");
    let err = refused(dir.path(), "--trajectory", &missing, "No such file");
    assert_eq!(err.matches("No such file").count(), 1, "{err}");
    assert_eq!(err.matches("os error 2").count(), 1, "{err}");
}

#[test]
fn text_that_is_not_utf8_is_named_once_with_its_line() {
    let dir = tempfile::tempdir().unwrap();
    let obs = dir.path().join("obs.csv");
    std::fs::write(
        &obs,
        b"time,range,scan_angle\n1000.0,1000,0\n1000.5,10\xe900,1\n".as_slice(),
    )
    .unwrap();
    let err = refused(dir.path(), "--observations", &obs, "line 3");
    assert_eq!(err.matches("UTF-8").count(), 1, "{err}");

    let sensor = dir.path().join("sensor.toml");
    let mut text = std::fs::read(fixture("toml/sensor.toml")).unwrap();
    text.extend_from_slice(b"# caf\xe9\n");
    std::fs::write(&sensor, &text).unwrap();
    let lines = text.iter().filter(|&&b| b == b'\n').count();
    let err = refused(dir.path(), "--sensor", &sensor, &format!("line {lines}"));
    assert_eq!(err.matches("UTF-8").count(), 1, "{err}");
}

#[test]
fn a_byte_order_mark_before_a_csv_header_is_accepted() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("obs.csv");
    std::fs::write(
        &p,
        "\u{feff}time,range,scan_angle\r\n1000.0,1000.5,-15\r\n1000.25,1001.5,-12.5\r\n",
    )
    .unwrap();
    let mut r = ObservationReader::open(&p).unwrap();
    let mut pulses = Vec::new();
    while r.read_chunk(&mut pulses, 10).unwrap() > 0 {}
    assert_eq!(pulses.len(), 2);
    assert_eq!((pulses[1].time, pulses[1].range), (1000.25, 1001.5));
    // The lab and control CSVs share the reader.
    let lab = dir.path().join("range.csv");
    std::fs::write(
        &lab,
        "\u{feff}target_id,true_distance_m,measured_range_m\nT1,50,50.03\nT2,100,100.03\n",
    )
    .unwrap();
    assert_eq!(
        rigor::calibrate::range::read_targets(&lab).unwrap().len(),
        2
    );
}

#[test]
fn a_las_header_that_claims_more_than_the_file_holds_is_refused_before_reading() {
    let dir = tempfile::tempdir().unwrap();
    let seed = std::fs::read(fixture("las/ten_points_utm32n.las")).unwrap();
    // LAS 1.4: the 64-bit point count at byte 247.
    let mut b = seed.clone();
    b[247..255].copy_from_slice(&u64::MAX.to_le_bytes());
    let p = dir.path().join("huge.las");
    std::fs::write(&p, &b).unwrap();
    let o = Command::new(rigor_bin())
        .arg("info")
        .arg(&p)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("huge.las") && err.contains("points"), "{err}");
    // An EVLR said to hold 2^63 bytes.
    let mut b = seed;
    let len = b.len() as u64;
    b[235..243].copy_from_slice(&len.to_le_bytes());
    b[243..247].copy_from_slice(&1u32.to_le_bytes());
    let mut evlr = vec![0u8; 60];
    evlr[20..28].copy_from_slice(&(1u64 << 63).to_le_bytes());
    b.extend_from_slice(&evlr);
    std::fs::write(&p, &b).unwrap();
    let err = rigor::io::las::read_info(&p).unwrap_err().to_string();
    assert!(err.contains("EVLR"), "{err}");
}

#[test]
fn extra_bytes_descriptors_beyond_the_record_describe_nothing() {
    // The seed's records carry two float32 extra dimensions (8 bytes); say 4 in the header's
    // record length, so that the second descriptor points past every record.
    let dir = tempfile::tempdir().unwrap();
    let mut b = std::fs::read(fixture("las/ten_points_utm32n.las")).unwrap();
    let record_len = u16::from_le_bytes([b[105], b[106]]);
    b[105..107].copy_from_slice(&(record_len - 4).to_le_bytes());
    let p = dir.path().join("short.las");
    std::fs::write(&p, &b).unwrap();
    let info = rigor::io::las::read_info(&p).unwrap();
    assert_eq!(info.extra_dims, ["sigma_h"]);
    let mut n = 0;
    rigor::io::las::for_each_point(&p, |_, _, extras| {
        assert_eq!(extras.len(), 1);
        n += 1;
        Ok(())
    })
    .unwrap();
    assert!(n > 0);
}

/// Delivered strips that the fuzzer found breaking `tpu` (the `tpu` target): a LAZ chunk on
/// which laz-rs's decoder panics, a NaN offset, a VLR whose user id is not text. Each is bad
/// input: exit 2, a message naming the file, no panic's backtrace, nothing written.
#[test]
fn damaged_delivered_strips_are_bad_input_for_tpu() {
    let dir = tempfile::tempdir().unwrap();
    let seed = std::fs::read(fixture("tpu/twelve_points.las")).unwrap();
    let mut nan_offset = seed.clone();
    nan_offset[163..171].copy_from_slice(&f64::NAN.to_le_bytes()); // y offset
    let mut vlr_id = seed.clone();
    // The second VLR (the first is the WKT): its user id's first bytes not UTF-8.
    let header = usize::from(u16::from_le_bytes([seed[94], seed[95]]));
    let second =
        header + 54 + usize::from(u16::from_le_bytes([seed[header + 20], seed[header + 21]]));
    vlr_id[second + 2..second + 6].copy_from_slice(&[0xFF, 0xFE, 0xFD, 0xFC]);
    let nan = dir.path().join("nan_offset.las");
    let id = dir.path().join("vlr_user_id.las");
    std::fs::write(&nan, nan_offset).unwrap();
    std::fs::write(&id, vlr_id).unwrap();
    for (points, what) in [
        (fixture("tpu/found_decoder_panic.laz"), "corrupt"),
        (nan, "'y_offset' is NaN"),
        (id, "user id"),
    ] {
        for ext in ["las", "laz"] {
            let out = dir.path().join(format!("out.{ext}"));
            let o = Command::new(rigor_bin())
                .arg("tpu")
                .arg("--points")
                .arg(&points)
                .arg("--trajectory")
                .arg(fixture("sbet/five_epochs.out"))
                .arg("--sensor")
                .arg(fixture("toml/sensor.toml"))
                .arg("-o")
                .arg(&out)
                .env("RUST_BACKTRACE", "1")
                .output()
                .unwrap();
            let err = String::from_utf8_lossy(&o.stderr);
            assert_eq!(o.status.code(), Some(2), "{}: {err}", points.display());
            assert!(
                err.contains(&points.display().to_string()) && err.contains(what),
                "{}: {err}",
                points.display()
            );
            assert!(!err.contains("backtrace"), "{}: {err}", points.display());
            assert!(!out.exists(), "{}: an output was written", points.display());
        }
    }
}
