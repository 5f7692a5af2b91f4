//! The supervisor's own log, `RUN_DIR/supervisor.log`, beside the
//! terminal: the `stillwater` binary's log lines go to stderr and, from
//! the moment a run sets it ([`set`]), to that file too, so that the
//! recorder can put the supervisor's events (faults injected, hangs found,
//! restarts) into the recording beside the processes' own log lines.

use std::fs::File;
use std::io::Write;
use std::path::Path;
use std::sync::Mutex;

static FILE: Mutex<Option<File>> = Mutex::new(None);

/// The file the log lines go to from now on (appended; `None`: none).
pub fn set(path: Option<&Path>) -> std::io::Result<()> {
    let f = match path {
        Some(p) => Some(
            std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(p)?,
        ),
        None => None,
    };
    *FILE.lock().unwrap_or_else(|e| e.into_inner()) = f;
    Ok(())
}

/// A `tracing_subscriber` writer: stderr, and the file if one is set.
#[derive(Debug, Clone, Copy, Default)]
pub struct Tee;

impl Write for Tee {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        if let Some(f) = FILE.lock().unwrap_or_else(|e| e.into_inner()).as_mut() {
            // the terminal matters more than the copy: a failed copy is dropped
            let _ = f.write_all(buf);
        }
        std::io::stderr().write_all(buf)?;
        Ok(buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        std::io::stderr().flush()
    }
}

impl<'a> tracing_subscriber::fmt::MakeWriter<'a> for Tee {
    type Writer = Tee;

    fn make_writer(&'a self) -> Self::Writer {
        Tee
    }
}
