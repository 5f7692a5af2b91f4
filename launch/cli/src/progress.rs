//! A tiny progress bar over simulated control cycles, on stderr.
//!
//! Hidden (a no-op) unless requested *and* stderr is a terminal *and* the
//! `CI` environment variable is unset or empty, so logs and CI output stay
//! clean.

use std::ffi::OsStr;
use std::io::IsTerminal;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// Progress over a known number of control cycles.
pub struct Progress {
    bar: ProgressBar,
}

/// Whether a bar should be drawn: requested, stderr is a terminal, and the
/// `CI` variable is unset or empty.
pub fn should_enable(requested: bool, stderr_is_tty: bool, ci: Option<&OsStr>) -> bool {
    requested && stderr_is_tty && ci.is_none_or(|v| v.is_empty())
}

impl Progress {
    /// A bar over `total_cycles`; drawn only if `enabled` and the
    /// environment allows it (see [`should_enable`]).
    pub fn new(total_cycles: u64, enabled: bool) -> Self {
        let ci = std::env::var_os("CI");
        let on = should_enable(enabled, std::io::stderr().is_terminal(), ci.as_deref());
        Self::with_enabled(total_cycles, on)
    }

    /// A bar that is drawn iff `on`, regardless of the environment.
    pub fn with_enabled(total_cycles: u64, on: bool) -> Self {
        let bar = if on {
            let bar =
                ProgressBar::with_draw_target(Some(total_cycles), ProgressDrawTarget::stderr());
            // The template is a constant; fall back to the default style if
            // indicatif ever rejects it.
            if let Ok(style) = ProgressStyle::with_template(
                "{spinner} [{elapsed_precise}] {wide_bar} {pos}/{len} cycles ({per_sec}, eta {eta})",
            ) {
                bar.set_style(style);
            }
            bar
        } else {
            ProgressBar::hidden()
        };
        Progress { bar }
    }

    /// Advance by `n` cycles.
    pub fn inc(&self, n: u64) {
        self.bar.inc(n);
    }

    /// Finish the bar (leaves the final state on screen when drawn).
    pub fn finish(&self) {
        self.bar.finish();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn enable_rules() {
        assert!(should_enable(true, true, None));
        assert!(should_enable(true, true, Some(OsStr::new(""))));
        assert!(!should_enable(true, true, Some(OsStr::new("true"))));
        assert!(!should_enable(true, false, None));
        assert!(!should_enable(false, true, None));
    }

    #[test]
    fn hidden_bar_still_counts() {
        let p = Progress::with_enabled(100, false);
        assert!(p.bar.is_hidden());
        p.inc(40);
        p.inc(2);
        assert_eq!(p.bar.position(), 42);
        p.finish();
        // Under `cargo test` stderr is captured or piped in CI.
        let q = Progress::new(10, false);
        assert!(q.bar.is_hidden());
    }
}
