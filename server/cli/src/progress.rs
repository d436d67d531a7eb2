//! Progress bars on stderr for long commands (`indicatif`): a bar with the count, the rate
//! and the time left, drawn only when stderr is a terminal (redirected output and CI logs get
//! none), cleared when the work is done so the summary line stands alone.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// A bar of `len` steps of `unit` (e.g. "ticks", "frames"), hidden when stderr is not a
/// terminal.
pub fn bar(len: u64, unit: &str) -> ProgressBar {
    let bar = ProgressBar::with_draw_target(Some(len), ProgressDrawTarget::stderr());
    let template = format!("[{{bar:30}}] {{pos}}/{{len}} {unit} ({{per_sec}}, {{eta}} left)");
    if let Ok(style) = ProgressStyle::with_template(&template) {
        bar.set_style(style.progress_chars("#>-"));
    }
    bar
}
