//! The trace of a run until stopped, kept bounded: one cycle in
//! `decimation`, rotated every `segment_rows` rows (`trace.csv` becomes
//! `trace-NNNN.csv`, numbered from 1), the newest `kept` segments kept
//! beside the current `trace.csv`. The disk a run uses is then at most
//! `(kept + 1) · segment_rows` rows, whatever its length
//! (`docs/operating.md` has the figures).

use std::path::{Path, PathBuf};

use crate::trace::{TraceError, TraceRow, TraceWriter};

/// How a trace is bounded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rotation {
    /// One cycle in this many is written (1: all).
    pub decimation: u32,
    /// Rows of one segment.
    pub segment_rows: u64,
    /// Rotated segments kept.
    pub kept: u32,
}

/// `trace.csv` of `dir`, written whole (no rotation) or bounded.
pub struct RotatingTrace {
    dir: PathBuf,
    rotation: Option<Rotation>,
    writer: TraceWriter,
    /// Rows written into the rotated segments (this instance's and earlier).
    rotated_rows: u64,
    next_index: u32,
}

/// The segment file `trace-NNNN.csv`.
pub fn segment_name(index: u32) -> String {
    format!("trace-{index:04}.csv")
}

/// The index of segment file `name`, if it is one.
pub fn segment_index(name: &str) -> Option<u32> {
    name.strip_prefix("trace-")?
        .strip_suffix(".csv")?
        .parse::<u32>()
        .ok()
}

/// The indices of the segments in `dir`, ascending.
pub fn segments(dir: &Path) -> Vec<u32> {
    let mut v: Vec<u32> = std::fs::read_dir(dir)
        .map(|rd| {
            rd.flatten()
                .filter_map(|e| segment_index(&e.file_name().to_string_lossy()))
                .collect()
        })
        .unwrap_or_default();
    v.sort_unstable();
    v
}

impl RotatingTrace {
    /// Appends to `dir/trace.csv` (a restarted recorder goes on with it),
    /// numbering new segments after the ones already there.
    pub fn open(dir: &Path, rotation: Option<Rotation>) -> Result<Self, TraceError> {
        let writer = TraceWriter::append_or_create(&dir.join("trace.csv"))?;
        let next_index = segments(dir).last().map_or(1, |i| i + 1);
        Ok(RotatingTrace {
            dir: dir.to_path_buf(),
            rotation,
            writer,
            rotated_rows: 0,
            next_index,
        })
    }

    /// Writes `row` if the decimation keeps its cycle; rotates when the
    /// segment is full.
    pub fn push(&mut self, row: &TraceRow) -> Result<(), TraceError> {
        let Some(r) = self.rotation else {
            return self.writer.push(row);
        };
        let cycle = (row.t_s * 1000.0).round() as u64;
        if !cycle.is_multiple_of(u64::from(r.decimation.max(1))) {
            return Ok(());
        }
        self.writer.push(row)?;
        if self.writer.rows() >= r.segment_rows.max(1) {
            self.rotate(r)?;
        }
        Ok(())
    }

    /// `trace.csv` → `trace-NNNN.csv`, the oldest beyond `kept` removed, a
    /// fresh `trace.csv`.
    fn rotate(&mut self, r: Rotation) -> Result<(), TraceError> {
        let path = self.dir.join("trace.csv");
        let io = |source| TraceError::Io {
            path: path.clone(),
            source,
        };
        let fresh = TraceWriter::create(&self.dir.join(".trace.next.csv"))?;
        let old = std::mem::replace(&mut self.writer, fresh);
        self.rotated_rows += old.finish()?;
        let seg = self.dir.join(segment_name(self.next_index));
        std::fs::rename(&path, &seg).map_err(io)?;
        std::fs::rename(self.dir.join(".trace.next.csv"), &path).map_err(io)?;
        self.writer.set_path(&path);
        if let Some(old) = self.next_index.checked_sub(r.kept) {
            let _ = std::fs::remove_file(self.dir.join(segment_name(old)));
        }
        self.next_index += 1;
        Ok(())
    }

    /// Rows written by this instance (all files).
    pub fn rows(&self) -> u64 {
        self.rotated_rows + self.writer.rows()
    }

    /// Flushes the current file; the rows written by this instance.
    pub fn finish(self) -> Result<u64, TraceError> {
        Ok(self.rotated_rows + self.writer.finish()?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(cycle: u64) -> TraceRow {
        TraceRow {
            t_s: cycle as f64 / 1000.0,
            ..TraceRow::default()
        }
    }

    #[test]
    fn a_bounded_trace_decimates_rotates_and_forgets_the_oldest() {
        let dir = std::env::temp_dir().join(format!("sw-rot-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let r = Rotation {
            decimation: 10,
            segment_rows: 100,
            kept: 3,
        };
        let mut t = RotatingTrace::open(&dir, Some(r)).unwrap();
        for k in 0..10_050 {
            t.push(&row(k)).unwrap();
        }
        assert_eq!(t.finish().unwrap(), 1005);
        // 10 segments written, the newest 3 kept, 5 rows in trace.csv
        assert_eq!(segments(&dir), vec![8, 9, 10]);
        let last = crate::trace::read_trace(&dir.join(segment_name(10))).unwrap();
        assert_eq!(last.len(), 100);
        assert_eq!(last[0].t_s, 9.0);
        assert_eq!(last[99].t_s, 9.99);
        let cur = crate::trace::read_trace(&dir.join("trace.csv")).unwrap();
        assert_eq!(
            cur.iter().map(|r| r.t_s).collect::<Vec<_>>(),
            vec![10.0, 10.01, 10.02, 10.03, 10.04]
        );
        // a restarted recorder goes on after the last segment
        let mut t = RotatingTrace::open(&dir, Some(r)).unwrap();
        for k in 10_050..11_000 {
            t.push(&row(k)).unwrap();
        }
        t.finish().unwrap();
        assert_eq!(segments(&dir), vec![9, 10, 11]);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn without_rotation_every_row_is_written() {
        let dir = std::env::temp_dir().join(format!("sw-rot-all-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let mut t = RotatingTrace::open(&dir, None).unwrap();
        for k in 0..250 {
            t.push(&row(k)).unwrap();
        }
        assert_eq!(t.finish().unwrap(), 250);
        assert!(segments(&dir).is_empty());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
