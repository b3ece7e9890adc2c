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
