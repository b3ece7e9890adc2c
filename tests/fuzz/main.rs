//! Mutation fuzzing of every reader of rigor, on stable Rust (`cargo fuzz` needs nightly).
//!
//! Its own test binary, not a module of `tests/integration`: it needs its own global allocator
//! (to see every allocation of a case) and its own process (a case that aborts or hangs must not
//! take other tests with it). Per target it takes the seeds in `fixtures/fuzz/<target>/`,
//! mutates them, writes each case to a file (the readers take paths) and runs the reader on it,
//! failing on a panic, a case slower than [`HANG_S`], or an allocation past [`ALLOC_LIMIT`]
//! (single or peak). Cases that fail (and the first few internal errors) are copied to
//! `target/fuzz-crashes/`.
//!
//! ```text
//! cargo test --release --test fuzz                        # every target, 15 s each (CI)
//! cargo test --release --test fuzz -- --seconds 600 las   # one target, 10 minutes
//! cargo test --release --test fuzz -- --make-seeds        # rewrite fixtures/fuzz/
//! ```
//!
//! `RIGOR_FUZZ_SECONDS` sets the per-target time when `--seconds` is not given, `--seed N` the
//! random seed (else the clock's).

mod alloc;
mod mutate;
mod seeds;
mod targets;

use std::panic::AssertUnwindSafe;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use rand::SeedableRng;
use rand::rngs::SmallRng;

#[global_allocator]
static ALLOC: alloc::Counting = alloc::Counting;

/// A case running longer than this is a hang. Not 10 s: PROJ's search for the operations from
/// WGS 84 to a CRS on a datum it does not know (a `tpu` case whose WKT's inverse flattening
/// was mutated) takes 4 s alone on the 2-core machine and passed 10 s once beside other work;
/// a hang is a case that never ends.
const HANG_S: u64 = 30;
/// No single allocation, and no case's peak, may pass this.
const ALLOC_LIMIT: usize = 1 << 30;

/// Milliseconds since [`EPOCH`] when the running case started; 0 when none runs.
static CASE_START_MS: AtomicU64 = AtomicU64::new(0);
static QUIET_PANICS: AtomicBool = AtomicBool::new(false);
/// The file of the running target's cases, for the watchdog.
static CURRENT_CASE: std::sync::Mutex<Option<PathBuf>> = std::sync::Mutex::new(None);

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut seconds = std::env::var("RIGOR_FUZZ_SECONDS")
        .ok()
        .and_then(|s| s.parse::<f64>().ok())
        .unwrap_or(15.0);
    let mut seed = None;
    let mut wanted = Vec::new();
    let mut make_seeds = false;
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--seconds" => seconds = it.next().and_then(|s| s.parse().ok()).expect("--seconds N"),
            "--seed" => seed = it.next().and_then(|s| s.parse().ok()),
            "--make-seeds" => make_seeds = true,
            s if s.starts_with('-') => {} // libtest flags cargo may pass on
            s => wanted.push(s.to_string()),
        }
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    if make_seeds {
        seeds::write_all(&root.join("fixtures/fuzz"));
        return;
    }
    let targets: Vec<&targets::Target> = targets::ALL
        .iter()
        .filter(|t| wanted.is_empty() || wanted.iter().any(|w| w == t.name))
        .collect();
    if targets.is_empty() {
        // A filter meant for other tests.
        return;
    }
    let seed = seed.unwrap_or_else(|| {
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos() as u64)
            .unwrap_or(1)
    });
    quiet_panics();
    start_watchdog();
    let work = root.join("target/fuzz-work");
    let crashes = root.join("target/fuzz-crashes");
    let mut failed = false;
    println!("fuzz: seed {seed}, {seconds} s per target");
    for (k, t) in targets.iter().enumerate() {
        let mut rng = SmallRng::seed_from_u64(seed.wrapping_add(k as u64));
        let report = run_target(t, root, &work, &crashes, seconds, &mut rng);
        println!(
            "fuzz {:<7} {:>6.1} s {:>9} cases {:>8.0} cases/s  slowest {:>5.2} s  peak {:>7.1} MiB  largest {:>7.1} MiB  \
             panics {}  bad-input errors {}  internal errors {}",
            t.name,
            report.elapsed,
            report.cases,
            report.cases as f64 / report.elapsed,
            report.slowest,
            report.peak as f64 / 1048576.0,
            report.largest as f64 / 1048576.0,
            report.panics,
            report.bad_input,
            report.internal
        );
        failed |= report.panics > 0 || report.over_limit > 0;
    }
    if failed {
        eprintln!("fuzz: failures; their inputs are in {}", crashes.display());
        std::process::exit(1);
    }
}

#[derive(Default)]
struct Report {
    cases: u64,
    elapsed: f64,
    /// The longest one case took (s).
    slowest: f64,
    peak: usize,
    largest: usize,
    panics: u64,
    over_limit: u64,
    bad_input: u64,
    internal: u64,
}

fn run_target(
    t: &targets::Target,
    root: &Path,
    work: &Path,
    crashes: &Path,
    seconds: f64,
    rng: &mut SmallRng,
) -> Report {
    let corpus = mutate::load_corpus(&root.join("fixtures/fuzz").join(t.name));
    assert!(!corpus.is_empty(), "no seeds in fixtures/fuzz/{}", t.name);
    let dir = work.join(t.name);
    std::fs::create_dir_all(&dir).expect("target/fuzz-work");
    let case = dir.join(format!("case.{}", t.ext));
    println!(
        "fuzz {}: {} seeds, the running case is {}",
        t.name,
        corpus.len(),
        case.display()
    );
    let mut report = Report::default();
    let start = Instant::now();
    let budget = Duration::from_secs_f64(seconds);
    *CURRENT_CASE.lock().unwrap() = Some(case.clone());
    while start.elapsed() < budget {
        // The seeds themselves first, then mutants.
        let bytes = match corpus.get(report.cases as usize) {
            Some(seed) => seed.clone(),
            None => mutate::mutant(&corpus, t, rng),
        };
        std::fs::write(&case, &bytes).expect("write the case");
        let base = alloc::reset_peak();
        CASE_START_MS.store(now_ms().max(1), Ordering::SeqCst);
        let began = Instant::now();
        let outcome = std::panic::catch_unwind(AssertUnwindSafe(|| (t.run)(&case)));
        report.slowest = report.slowest.max(began.elapsed().as_secs_f64());
        CASE_START_MS.store(0, Ordering::SeqCst);
        let (peak, largest) = alloc::case_stats(base);
        report.peak = report.peak.max(peak);
        report.largest = report.largest.max(largest);
        report.cases += 1;
        let keep = |why: &str| {
            std::fs::create_dir_all(crashes).expect("target/fuzz-crashes");
            let to = crashes.join(format!("{}-{}-{}.{}", t.name, why, report.cases, t.ext));
            std::fs::copy(&case, &to).expect("keep the case");
            eprintln!("fuzz {}: {why}, input kept as {}", t.name, to.display());
        };
        match outcome {
            Err(p) => {
                report.panics += 1;
                eprintln!("fuzz {}: panic: {}", t.name, panic_text(&p));
                keep("panic");
            }
            Ok(o) => {
                report.bad_input += o.bad_input;
                report.internal += o.internal.len() as u64;
                if let Some(m) = o.internal.first()
                    && report.internal <= 3
                {
                    eprintln!("fuzz {}: internal error on bad input: {m}", t.name);
                    keep("internal");
                }
            }
        }
        if peak > ALLOC_LIMIT {
            report.over_limit += 1;
            keep("alloc");
        }
    }
    report.elapsed = start.elapsed().as_secs_f64();
    report
}

fn panic_text(p: &Box<dyn std::any::Any + Send>) -> String {
    p.downcast_ref::<String>()
        .cloned()
        .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
        .unwrap_or_else(|| "(no message)".into())
}

/// Panics are reported by the runner with their input; the default hook's text for each (and
/// its backtrace) would drown the report.
fn quiet_panics() {
    let default = std::panic::take_hook();
    QUIET_PANICS.store(true, Ordering::SeqCst);
    std::panic::set_hook(Box::new(move |info| {
        if QUIET_PANICS.load(Ordering::SeqCst) {
            // laz-rs's decoder panics on some corrupt chunks, which rigor's readers turn into
            // bad input (`io::las::guarded_read`); a panic that escapes is still counted.
            if !info.location().is_some_and(rigor::io::las::panicked_in_laz) {
                eprintln!("fuzz: {info}");
            }
        } else {
            default(info);
        }
    }));
}

static EPOCH: std::sync::OnceLock<Instant> = std::sync::OnceLock::new();

fn now_ms() -> u64 {
    EPOCH.get_or_init(Instant::now).elapsed().as_millis() as u64
}

/// Ends the process when a case runs past [`HANG_S`], its input copied to
/// `target/fuzz-crashes/hang-*`.
fn start_watchdog() {
    now_ms();
    std::thread::spawn(|| {
        loop {
            std::thread::sleep(Duration::from_millis(250));
            let started = CASE_START_MS.load(Ordering::SeqCst);
            if started != 0 && now_ms().saturating_sub(started) > HANG_S * 1000 {
                eprintln!("fuzz: a case has run for more than {HANG_S} s: a hang");
                if let Some(case) = CURRENT_CASE.lock().ok().and_then(|c| c.clone()) {
                    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
                    let dir = root.join("target/fuzz-crashes");
                    let name = case.file_name().unwrap_or_default().to_string_lossy();
                    let to = dir.join(format!("hang-{now}-{name}", now = now_ms()));
                    let _ = std::fs::create_dir_all(&dir);
                    let _ = std::fs::copy(&case, &to);
                    eprintln!("fuzz: its input is kept as {}", to.display());
                }
                std::process::exit(3);
            }
        }
    });
}
