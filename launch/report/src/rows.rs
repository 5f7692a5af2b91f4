//! The trace rows a report is made of: from the run's recording
//! (`run.mcap` and its rotated files) where there is one, else from
//! `trace.csv` (a run with `[record] mcap = false`, or of an older build).

use std::path::Path;

use recorder::recording::{self, Channel};
use recorder::trace::{self, TraceRow};

/// Rows and where they came from.
#[derive(Debug)]
pub struct Loaded {
    pub rows: Vec<TraceRow>,
    /// "run.mcap" (or "run.mcap, newest file"), or "trace.csv".
    pub source: String,
    /// Files of the recording not read whole ("FILE: where").
    pub damage: Vec<String>,
}

/// The channels of the trace: the truth and both chains' three.
pub const TRACE_CHANNELS: [Channel; 7] = [
    Channel::Truth,
    Channel::Est,
    Channel::Torque,
    Channel::Cmd,
    Channel::EstB,
    Channel::TorqueB,
    Channel::CmdB,
];

/// The rows of the run in `dir`. A run until stopped gives the rows of
/// the recording's newest file only (at most `record.segment_s`), as its
/// trace keeps its current segment.
pub fn load(dir: &Path, until_stopped: bool) -> Result<Loaded, String> {
    let files = recording::write::files(dir);
    if files.is_empty() {
        return trace::read_trace(&dir.join("trace.csv"))
            .map(|rows| Loaded {
                rows,
                source: "trace.csv".into(),
                damage: Vec::new(),
            })
            .map_err(|e| e.to_string());
    }
    let rec = if until_stopped {
        // the newest file that reads
        recording::read::read_file(&files[files.len() - 1], &TRACE_CHANNELS)
    } else {
        recording::read_dir(dir, &TRACE_CHANNELS)
    }
    .map_err(|e| e.to_string())?;
    Ok(Loaded {
        rows: recording::trace_rows(&rec),
        source: if until_stopped {
            "the recording's newest file".into()
        } else {
            "run.mcap".into()
        },
        damage: rec.damage(),
    })
}
