//! SIGINT, SIGTERM and SIGKILL at random moments of `simulate`, `georef`, `planes`, `adjust`
//! and `demo`: the folder holds the complete previous state or the complete new one (file set
//! and contents against a reference run), and no temporary file. After SIGKILL nothing of
//! rigor can run, so that is checked after the next run of the same command.

use std::collections::BTreeMap;
use std::ffi::OsString;
use std::hash::{Hash, Hasher};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

use super::common::rigor_bin;

/// Every file under `dir` (relative path → digest); empty for a missing folder.
type State = BTreeMap<String, u64>;

/// A JSON document's content without its run times (`seconds_per_iteration`, a source file's
/// `from_modified_ns`, …), which differ
/// between two runs of the same command.
fn without_times(v: &mut serde_json::Value) {
    match v {
        serde_json::Value::Object(m) => {
            m.retain(|k, _| !k.contains("seconds") && !k.contains("modified"));
            m.values_mut().for_each(without_times);
        }
        serde_json::Value::Array(a) => a.iter_mut().for_each(without_times),
        _ => {}
    }
}

fn digest(path: &Path) -> u64 {
    let bytes = std::fs::read(path).unwrap();
    let mut h = std::collections::hash_map::DefaultHasher::new();
    let json = path.extension().is_some_and(|e| e == "json");
    match serde_json::from_slice::<serde_json::Value>(&bytes) {
        Ok(mut v) if json => {
            without_times(&mut v);
            v.to_string().hash(&mut h);
        }
        _ => bytes.hash(&mut h),
    }
    h.finish()
}

fn snapshot(dir: &Path) -> State {
    fn walk(root: &Path, dir: &Path, out: &mut State) {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return;
        };
        for e in entries {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(root, &p, out);
            } else {
                let rel = p.strip_prefix(root).unwrap().to_string_lossy().into_owned();
                // A temporary may vanish while we look (it is someone's, not ours to read).
                let d = if rel.ends_with(".tmp") { 0 } else { digest(&p) };
                out.insert(rel, d);
            }
        }
    }
    let mut out = State::new();
    walk(dir, dir, &mut out);
    out
}

fn leftovers(s: &State) -> Vec<&String> {
    s.keys().filter(|k| k.ends_with(".tmp")).collect()
}

fn copy_tree(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let p = e.unwrap().path();
        let dst = to.join(p.file_name().unwrap());
        if p.is_dir() {
            copy_tree(&p, &dst);
        } else {
            std::fs::copy(&p, &dst).unwrap();
        }
    }
}

fn rigor(args: &[OsString]) -> Command {
    let mut c = Command::new(rigor_bin());
    c.args(args).env("RIGOR_DEVICE", "cpu");
    c
}

fn run_ok(args: &[OsString]) {
    let o = rigor(args).output().unwrap();
    assert!(
        o.status.success(),
        "rigor {args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

fn os(args: &[&dyn AsRef<std::ffi::OsStr>]) -> Vec<OsString> {
    args.iter().map(|a| a.as_ref().to_os_string()).collect()
}

/// One verb: `work` is the folder it writes into, `prev` a saved copy of its previous state
/// (`None`: the folder does not exist yet).
struct Case<'a> {
    name: &'a str,
    work: PathBuf,
    prev: Option<PathBuf>,
    args: Vec<OsString>,
}

impl Case<'_> {
    fn restore(&self) {
        let _ = std::fs::remove_dir_all(&self.work);
        if let Some(p) = &self.prev {
            copy_tree(p, &self.work);
        }
    }

    /// `runs` trials, signals INT, TERM, KILL in turn, each at a random moment of the
    /// reference run's duration (some runs finish first: a run's time varies).
    fn check(&self, runs: usize, rng: &mut StdRng) -> [usize; 2] {
        let before = snapshot(&self.work);
        let t = Instant::now();
        run_ok(&self.args);
        let took = t.elapsed();
        let after = snapshot(&self.work);
        assert!(leftovers(&after).is_empty(), "{}: {after:?}", self.name);
        assert_ne!(before, after, "{}: the run changes nothing", self.name);
        let (mut interrupted, mut finished) = (0, 0);
        for i in 0..runs {
            let sig = [libc::SIGINT, libc::SIGTERM, libc::SIGKILL][i % 3];
            self.restore();
            assert_eq!(snapshot(&self.work), before, "{}: restore", self.name);
            let delay = took.mul_f64(rng.random_range(0.0..1.0));
            let child = rigor(&self.args)
                .stdout(Stdio::null())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap();
            std::thread::sleep(delay);
            // SAFETY: signalling our own child, not yet waited for.
            unsafe { libc::kill(child.id() as libc::pid_t, sig) };
            let o = child.wait_with_output().unwrap();
            let err = String::from_utf8_lossy(&o.stderr);
            let what = format!(
                "{} run {i}: signal {sig} after {delay:?} (reference {took:?}), {:?}: {err}",
                self.name, o.status
            );
            let code = o.status.code();
            if code == Some(0) {
                finished += 1;
            } else {
                interrupted += 1;
            }
            let now = snapshot(&self.work);
            if sig == libc::SIGKILL {
                // Nothing ran; the next run of the same command sweeps and completes.
                if code != Some(0) {
                    run_ok(&self.args);
                }
                let now = snapshot(&self.work);
                assert!(leftovers(&now).is_empty(), "{what}\n{now:?}");
                assert_eq!(now, after, "{what}");
                continue;
            }
            use std::os::unix::process::ExitStatusExt;
            match code {
                Some(0) => assert_eq!(now, after, "{what}"),
                Some(c) => {
                    assert_eq!(c, 128 + sig, "{what}");
                    assert!(err.contains("interrupted"), "{what}");
                }
                // Before the handler was installed (nothing written yet).
                None => assert_eq!(o.status.signal(), Some(sig), "{what}"),
            }
            assert!(leftovers(&now).is_empty(), "{what}\n{now:?}");
            assert!(now == before || now == after, "{what}\n{now:?}");
        }
        [interrupted, finished]
    }
}

const SIM: &str = "[site]\nsize_m = [300.0, 300.0]\n[scene]\nbuildings = 6\ntrees = 10\n\
                   [flight]\nstrips = 2\nlength_m = 80.0\n[scanner]\npulse_rate_hz = 8000.0\n";

#[test]
fn signals_leave_the_previous_or_the_new_state_and_no_temporary() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    let saved = root.join("saved");
    let cfg = root.join("sim.toml");
    std::fs::write(&cfg, SIM).unwrap();
    let cfg_other = root.join("other.toml");
    std::fs::write(&cfg_other, format!("seed = 7\n{SIM}")).unwrap();
    let mut rng = StdRng::seed_from_u64(16);
    let runs = 21;
    let mut counts = Vec::new();

    // simulate over a block of another seed.
    let blk = root.join("blk");
    run_ok(&os(&[&"simulate", &"--config", &cfg_other, &"-o", &blk]));
    copy_tree(&blk, &saved.join("blk"));
    let simulate = Case {
        name: "simulate",
        work: blk.clone(),
        prev: Some(saved.join("blk")),
        args: os(&[&"simulate", &"--config", &cfg, &"-o", &blk]),
    };
    counts.push((simulate.name, simulate.check(runs, &mut rng)));

    // georef over a previous LAZ and precision map (another strip id).
    let g = |id: &str| {
        os(&[
            &"georef",
            &"--trajectory",
            &blk.join("L01.out"),
            &"--accuracy",
            &blk.join("L01.smrmsg"),
            &"--observations",
            &blk.join("L01.obs"),
            &"--sensor",
            &blk.join("sensor.toml"),
            &"--strip-id",
            &id,
            &"--precision-map",
            &blk.join("L01.png"),
            &"-o",
            &blk.join("L01.laz"),
        ])
    };
    run_ok(&simulate.args);
    run_ok(&g("2"));
    copy_tree(&blk, &saved.join("georef"));
    let georef = Case {
        name: "georef",
        work: blk.clone(),
        prev: Some(saved.join("georef")),
        args: g("1"),
    };
    counts.push((georef.name, georef.check(runs, &mut rng)));

    // planes on a fresh block: georeferences both strips, writes planes.json.
    std::fs::remove_dir_all(&blk).unwrap();
    run_ok(&simulate.args);
    copy_tree(&blk, &saved.join("planes"));
    let project = blk.join("project.toml");
    let planes = Case {
        name: "planes",
        work: blk.clone(),
        prev: Some(saved.join("planes")),
        args: os(&[&"planes", &"--project", &project]),
    };
    counts.push((planes.name, planes.check(runs, &mut rng)));

    // adjust after planes (run once more: the last trial may have left the previous state).
    run_ok(&planes.args);
    // adjust: adjustment.json, adjusted sensor, histogram, adjusted strips.
    let adjust = Case {
        name: "adjust",
        work: blk.clone(),
        prev: Some(saved.join("adjust")),
        args: os(&[&"adjust", &"--project", &project]),
    };
    copy_tree(&blk, &saved.join("adjust"));
    counts.push((adjust.name, adjust.check(runs, &mut rng)));

    // demo into a folder that does not exist yet.
    let d = root.join("demo");
    let demo = Case {
        name: "demo",
        work: d.clone(),
        prev: None,
        args: os(&[&"demo", &"--config", &cfg, &"--device", &"cpu", &"-o", &d]),
    };
    counts.push((demo.name, demo.check(runs, &mut rng)));

    for (name, [interrupted, finished]) in &counts {
        eprintln!("{name}: {interrupted} runs interrupted, {finished} finished first");
        // The moments are spread over the run: many runs are cut short.
        assert!(*interrupted >= runs / 3, "{name}: {interrupted} of {runs}");
    }
}
