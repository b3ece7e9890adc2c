//! `rigor run-unit`: a block's plan run unit by unit, as a job array would, gives the CLI
//! verbs' outputs byte for byte; bad units are refused with exit 2.

use std::path::Path;
use std::process::Command;

use super::common::{rigor_bin, simulate_block};

const SMALL: &str = "[site]\nsize_m = [500.0, 500.0]\n[scene]\nbuildings = 10\ntrees = 20\n[flight]\nstrips = 2\ncross_strips = 1\nlength_m = 300.0\n[scanner]\npulse_rate_hz = 20000.0\n";

fn rigor(args: &[&std::ffi::OsStr]) -> std::process::Output {
    Command::new(rigor_bin()).args(args).output().unwrap()
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let dst = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &dst);
        } else {
            std::fs::copy(e.path(), dst).unwrap();
        }
    }
}

#[test]
fn the_plan_run_unit_by_unit_equals_the_cli_verbs() {
    let tmp = tempfile::tempdir().unwrap();
    let sim = simulate_block(tmp.path(), SMALL);
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    copy_dir(&sim, &a);
    copy_dir(&sim, &b);
    // The CLI verbs on b.
    for verb in ["planes", "adjust", "verify", "report"] {
        let o = rigor(&[
            verb.as_ref(),
            "--project".as_ref(),
            b.join("project.toml").as_os_str(),
        ]);
        assert!(
            o.status.success(),
            "{verb}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
    // The plan on a, one process per unit.
    let o = rigor(&[
        "run-unit".as_ref(),
        "--plan".as_ref(),
        a.join("project.toml").as_os_str(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let waves: Vec<Vec<serde_json::Value>> = serde_json::from_slice(&o.stdout).unwrap();
    let sizes: Vec<usize> = waves.iter().map(Vec::len).collect();
    assert_eq!(sizes, [3, 1, 1, 2, 1, 1, 3, 6, 1, 1, 1]);
    for (w, wave) in waves.iter().enumerate() {
        // Within a wave, in reverse: the order must not matter.
        for (i, unit) in wave.iter().enumerate().rev() {
            let f = tmp.path().join(format!("u{w}_{i}.json"));
            std::fs::write(&f, unit.to_string()).unwrap();
            let o = rigor(&["run-unit".as_ref(), f.as_os_str()]);
            assert!(
                o.status.success(),
                "{unit}: {}",
                String::from_utf8_lossy(&o.stderr)
            );
            let done: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
            assert!(done["seconds"].as_f64().is_some(), "{done}");
        }
    }
    let (oa, ob) = (a.join("out"), b.join("out"));
    let same = |f: &str| {
        assert_eq!(
            std::fs::read(oa.join(f)).unwrap(),
            std::fs::read(ob.join(f)).unwrap(),
            "{f} differs"
        )
    };
    for f in [
        "planes.json",
        "L01.laz",
        "L03.laz",
        "sensor.adjusted.toml",
        "adjusted/L01.laz",
        "adjusted/L02.laz",
        "adjusted/L03.laz",
    ] {
        same(f);
    }
    let json = |d: &Path| -> serde_json::Value {
        serde_json::from_slice(&std::fs::read(d.join("adjustment.json")).unwrap()).unwrap()
    };
    let (ja, jb) = (json(&oa), json(&ob));
    assert!(!ja["parameters"].as_object().unwrap().is_empty());
    assert_eq!(ja["parameters"], jb["parameters"]);
    assert_eq!(ja["strips"], jb["strips"]);
    assert_eq!(ja["sigma0"], jb["sigma0"]);
    // Verification from six strip passes equals the one pass of `rigor verify`, but for
    // the paths of the two folders.
    let verification = |d: &Path, root: &Path| {
        let text = std::fs::read_to_string(d.join("verification.json")).unwrap();
        text.replace(&root.display().to_string(), "ROOT")
    };
    assert_eq!(verification(&oa, &a), verification(&ob, &b));
    for f in [
        "verify_dh.png",
        "verify_residuals.png",
        "diff_L01_L02_after.tif",
    ] {
        same(f);
    }
    assert!(oa.join("report.html").is_file());
    assert!(
        !oa.join(".units").exists(),
        "the finish unit removes the intermediate results"
    );
}

#[test]
fn bad_units_are_refused_naming_the_file() {
    let tmp = tempfile::tempdir().unwrap();
    let f = tmp.path().join("u.json");
    std::fs::write(&f, r#"{"unit": "georef", "project": "p.toml", "strp": 0}"#).unwrap();
    let o = rigor(&["run-unit".as_ref(), f.as_os_str()]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("u.json") && err.contains("not a unit of work"),
        "{err}"
    );
    // A later unit before the one it needs.
    let sim = simulate_block(tmp.path(), SMALL);
    let unit = serde_json::json!({"unit": "planes_match", "project": sim.join("project.toml")});
    std::fs::write(&f, unit.to_string()).unwrap();
    let o = rigor(&["run-unit".as_ref(), f.as_os_str()]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("run the unit planes_prepare"), "{err}");
    assert!(!sim.join("out").exists(), "a refused unit writes nothing");
    let run = |unit: serde_json::Value| {
        std::fs::write(&f, unit.to_string()).unwrap();
        rigor(&["run-unit".as_ref(), f.as_os_str()])
    };
    let project = sim.join("project.toml");
    // A planes_strip unit that was not run in this block run: its patches from an earlier
    // run must not stand in for it.
    for strip in 0..3 {
        let o = run(serde_json::json!({"unit": "georef", "project": project, "strip": strip}));
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let prepare = serde_json::json!({"unit": "planes_prepare", "project": project});
    assert!(run(prepare.clone()).status.success());
    for strip in 0..3 {
        let o =
            run(serde_json::json!({"unit": "planes_strip", "project": project, "strip": strip}));
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    assert!(run(prepare).status.success());
    let o = run(serde_json::json!({"unit": "planes_match", "project": project}));
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("patches_0.postcard") && err.contains("missing"),
        "{err}"
    );
    // A strip's point cloud that is another strip's observations file is refused, and the
    // observations stay as they were.
    let obs = sim.join("out").join("L02.laz");
    std::fs::copy(sim.join("L01.obs"), &obs).unwrap();
    let text = std::fs::read_to_string(&project).unwrap();
    std::fs::write(&project, text.replacen("\"L01.obs\"", "\"out/L02.laz\"", 1)).unwrap();
    let before = std::fs::read(&obs).unwrap();
    let o = run(serde_json::json!({"unit": "georef", "project": project, "strip": 1}));
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("L02.laz"), "{err}");
    assert_eq!(std::fs::read(&obs).unwrap(), before);
}

/// Partitions that load their files as a worker would and answer on threads of their own,
/// in reverse order: what `rigor.distributed` does, without Dask.
struct FileWorkers {
    leaves: Vec<rigor::adjust::partition::Leaf>,
    requests: usize,
}

impl rigor::adjust::partition::Partitions for FileWorkers {
    fn request(
        &mut self,
        r: &rigor::adjust::partition::Request,
    ) -> rigor::Result<rigor::adjust::partition::Reply> {
        use rigor::adjust::partition::{Reply, Request, merge_tree};
        self.requests += 1;
        // Through bytes, as they travel.
        let r = Request::from_bytes(&r.to_bytes()?)?;
        let mut replies: Vec<(usize, Vec<u8>)> = std::thread::scope(|s| {
            let handles: Vec<_> = self
                .leaves
                .iter_mut()
                .enumerate()
                .rev()
                .map(|(k, l)| {
                    let r = &r;
                    s.spawn(move || {
                        let reply = l.handle(r, &mut rigor::adjust::CpuAccumulator)?;
                        Ok::<_, rigor::Error>((k, reply.to_bytes()?))
                    })
                })
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().unwrap())
                .collect::<rigor::Result<Vec<_>>>()
        })?;
        replies.sort_by_key(|(k, _)| *k);
        let replies = replies
            .iter()
            .map(|(_, b)| Reply::from_bytes(b))
            .collect::<rigor::Result<Vec<_>>>()?;
        merge_tree(replies)
    }
}

impl rigor::adjust::partition::Remote for FileWorkers {
    fn start(&mut self, files: &[std::path::PathBuf]) -> rigor::Result<()> {
        self.leaves = files
            .iter()
            .map(|f| rigor::adjust::partition::Leaf::load(f))
            .collect::<rigor::Result<_>>()?;
        Ok(())
    }
}

/// The adjustment with its partitions written to files, loaded elsewhere and answering
/// through bytes gives the in-process adjustment's numbers bit for bit, with correlated
/// trajectory errors (the sandwich's shares travel too); the partition files are removed.
#[test]
fn remote_partitions_adjust_as_the_local_ones() {
    use rigor::stage::adjust::{AdjustParams, adjust_project, adjust_project_on};
    let tmp = tempfile::tempdir().unwrap();
    let sim = simulate_block(tmp.path(), SMALL);
    let project = sim.join("project.toml");
    let o = rigor(&["planes".as_ref(), "--project".as_ref(), project.as_os_str()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let p = rigor::project::Project::load(&project).unwrap();
    let params = AdjustParams {
        write_strips: false,
        partition_points: Some(100),
        trajectory_correlation: Some(1.0),
        ..AdjustParams::default()
    };
    let local = adjust_project(&p, &params, &rigor::stage::Silent).unwrap();
    let mut workers = FileWorkers {
        leaves: Vec::new(),
        requests: 0,
    };
    let remote = adjust_project_on(&p, &params, &rigor::stage::Silent, Some(&mut workers)).unwrap();
    // Partitions end at plane boundaries: this block's few tie planes hold hundreds of
    // points each.
    assert!(
        workers.leaves.len() >= 2,
        "{} partitions of {} points in {} planes",
        workers.leaves.len(),
        local.set.points.len(),
        local.set.planes.len()
    );
    assert!(workers.requests >= 3 * local.solution.iterations);
    let (a, b) = (&local.solution, &remote.solution);
    assert_eq!(a.x, b.x);
    assert_eq!(a.cofactor, b.cofactor);
    assert_eq!(a.covariance_scale, b.covariance_scale);
    assert_eq!(a.sigma0, b.sigma0);
    assert_eq!(a.history, b.history);
    assert_eq!(a.points, b.points);
    assert_eq!(a.planes, b.planes);
    assert!(a.trajectory_correlation_s > 0.0);
    assert!(!p.output_dir.join(".units/partitions").exists());
}
