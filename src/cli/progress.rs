//! Progress bars on a terminal, nothing in a pipe (indicatif hides itself when stderr is not
//! a terminal).

use indicatif::{ProgressBar, ProgressStyle};

/// A bar counting `unit`s towards a total that the first update sets.
pub fn bar(message: &str, unit: &str) -> ProgressBar {
    let pb = ProgressBar::new(0);
    pb.set_style(
        ProgressStyle::with_template(&format!(
            "{{msg}} [{{bar:40}}] {{human_pos}}/{{human_len}} {unit} ({{per_sec}}, eta {{eta}})"
        ))
        .expect("valid template")
        .progress_chars("=> "),
    );
    pb.set_message(message.to_string());
    pb
}

/// Runs `work` with a [`bar`] it can report (done, total) to, and clears the bar after.
pub fn with_bar<T>(
    message: &str,
    unit: &str,
    work: impl FnOnce(&(dyn Fn(u64, u64) + Sync)) -> T,
) -> T {
    let pb = bar(message, unit);
    let out = work(&|done, total| {
        pb.set_length(total);
        pb.set_position(done);
    });
    pb.finish_and_clear();
    out
}

/// The CLI's [`Reporter`](crate::stage::Reporter): lines on stdout, warnings on stderr, one
/// progress bar per running task.
#[derive(Default)]
pub struct Terminal {
    bars: std::sync::Mutex<Vec<(String, ProgressBar)>>,
}

impl crate::stage::Reporter for Terminal {
    fn message(&self, text: &str) {
        let bars = self.bars.lock().unwrap_or_else(|e| e.into_inner());
        match bars.last() {
            // Above the bar, not through it.
            Some((_, b)) => b.suspend(|| println!("{text}")),
            None => println!("{text}"),
        }
    }

    fn warning(&self, text: &str) {
        eprintln!("warning: {text}");
    }

    fn progress(&self, task: &str, unit: &str, done: u64, total: u64) {
        let mut bars = self.bars.lock().unwrap_or_else(|e| e.into_inner());
        let pb = match bars.iter().position(|(t, _)| t == task) {
            Some(k) => &bars[k].1,
            None => {
                bars.push((task.to_string(), bar(task, unit)));
                &bars.last().expect("just pushed").1
            }
        };
        pb.set_length(total);
        pb.set_position(done);
    }

    fn finish(&self, task: &str) {
        let mut bars = self.bars.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(k) = bars.iter().position(|(t, _)| t == task) {
            bars.remove(k).1.finish_and_clear();
        }
    }
}
