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
