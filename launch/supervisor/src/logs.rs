//! Warnings and errors in the processes' logs, for the run's summary.

use recorder::recording::log::strip_ansi;

/// Lines of a log that carry a warning or an error (ANSI colours removed).
pub fn warning_lines(text: &str) -> Vec<String> {
    text.lines()
        .map(strip_ansi)
        .filter(|l| l.contains("WARN") || l.contains("ERROR") || l.contains("error:"))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn warnings_are_found_in_logs_without_colours() {
        let log = "\x1b[2m2026\x1b[0m \x1b[33m WARN\x1b[0m proc: REAL-TIME SETTING NOT APPLIED\n\
                   2026 INFO ready\nstillwater-sensor: error: boom\n";
        let w = warning_lines(log);
        assert_eq!(w.len(), 2, "{w:?}");
        assert!(w[0].starts_with("2026  WARN proc"), "{:?}", w[0]);
    }
}
