//! The run's recording: `RUN_DIR/run.mcap` (and its rotated files), one
//! channel per service of the stack, every sample as it was published,
//! plus the run's context as metadata and its events on a log channel.
//! Written by the recorder process and by `stillwater sim` alike
//! ([`write::RunWriter`]), read back by the report and by replay
//! ([`read::read_dir`]). `docs/recording.md` says how to open it in
//! Foxglove or Lichtblick.

pub mod log;
pub mod read;
pub mod rows;
pub mod schema;
pub mod write;

pub use log::{LogLevel, LogLine};
pub use read::{read_dir, Rec, Recording};
pub use rows::trace_rows;
pub use schema::{Channel, Recorded};
pub use write::{RunWriter, WriteSettings};

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// The commit this binary was built from (`-dirty`: with changes not
/// committed; "unknown" without git).
pub const BUILD_COMMIT: &str = env!("STILLWATER_COMMIT");

/// The run's context, the metadata records at the start of every file:
/// `launch` (the effective launch file, `toml`), `build` (version,
/// commit), `machine` (`machine`'s pairs), `clock` (how the headers'
/// clock maps to the log times: `unix_minus_header_ns`, and `header_clock`)
/// and `run` (`mode`: "run" or "sim", and the iceoryx2 `prefix`).
pub fn context(
    launch_toml: &str,
    mode: &str,
    prefix: &str,
    machine: BTreeMap<String, String>,
    clock: &Clock,
) -> Vec<write::Metadata> {
    let pairs = |kv: &[(&str, String)]| -> BTreeMap<String, String> {
        kv.iter().map(|(k, v)| (k.to_string(), v.clone())).collect()
    };
    vec![
        ("launch".into(), pairs(&[("toml", launch_toml.to_string())])),
        (
            "build".into(),
            pairs(&[
                ("version", env!("CARGO_PKG_VERSION").to_string()),
                ("commit", BUILD_COMMIT.to_string()),
            ]),
        ),
        ("machine".into(), machine),
        (
            "clock".into(),
            pairs(&[
                ("header_clock", clock.header_clock.to_string()),
                (
                    "unix_minus_header_ns",
                    clock.unix_minus_header_ns.to_string(),
                ),
            ]),
        ),
        (
            "run".into(),
            pairs(&[("mode", mode.to_string()), ("prefix", prefix.to_string())]),
        ),
    ]
}

/// How the headers' clock maps to the recording's log times (ns since the
/// Unix epoch): `unix = header + unix_minus_header_ns`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Clock {
    /// "CLOCK_MONOTONIC" in the process stack, "simulated" in `stillwater sim`.
    pub header_clock: &'static str,
    pub unix_minus_header_ns: i128,
}

impl Clock {
    /// `header_ns` on the Unix clock.
    pub fn unix_ns(&self, header_ns: u64) -> u64 {
        (i128::from(header_ns) + self.unix_minus_header_ns).clamp(0, i128::from(u64::MAX)) as u64
    }

    /// The Unix time now (ns).
    pub fn unix_now_ns() -> u64 {
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64)
    }

    /// A simulated clock whose 0 is now.
    pub fn simulated_from_now() -> Clock {
        Clock {
            header_clock: "simulated",
            unix_minus_header_ns: i128::from(Self::unix_now_ns()),
        }
    }
}

/// `[record]` of the launch file: the recording of `stillwater run` and
/// `stillwater sim`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecordConfig {
    /// Write `run.mcap` (the recording); `trace.csv` is written either way.
    pub mcap: bool,
    /// Chunk compression: "zstd" or "none".
    pub compression: write::Compression,
    /// A chunk is finished and the file flushed this often (s): the most a
    /// recorder killed mid-run loses.
    pub flush_s: f64,
    /// `run.mcap` becomes `run-NNNN.mcap` at this size (MB; 0: never by size)...
    pub segment_mb: u64,
    /// ... or after this long (s; 0: never by time).
    pub segment_s: f64,
    /// Rotated files kept, the newest (0: all).
    pub segments_kept: u32,
}

impl Default for RecordConfig {
    fn default() -> Self {
        RecordConfig {
            mcap: true,
            compression: write::Compression::Zstd,
            flush_s: 1.0,
            segment_mb: 1024,
            segment_s: 600.0,
            segments_kept: 12,
        }
    }
}

impl RecordConfig {
    /// The key and reason of the first bad value.
    pub fn check(&self) -> Result<(), (&'static str, &'static str)> {
        if !(self.flush_s.is_finite() && (0.1..=60.0).contains(&self.flush_s)) {
            return Err(("record.flush_s", "must be in [0.1, 60] s"));
        }
        if self.segment_mb > 1 << 20 {
            return Err((
                "record.segment_mb",
                "must be at most 1048576 MB (0: no limit)",
            ));
        }
        let s = self.segment_s;
        if !(s.is_finite() && (s == 0.0 || (10.0..=86_400.0).contains(&s))) {
            return Err((
                "record.segment_s",
                "must be 0 (no limit) or in [10, 86400] s",
            ));
        }
        Ok(())
    }

    /// The writer's settings.
    pub fn settings(&self) -> WriteSettings {
        WriteSettings {
            compression: self.compression,
            flush_every_ns: (self.flush_s * 1e9) as u64,
            segment_bytes: self.segment_mb << 20,
            segment_ns: (self.segment_s * 1e9) as u64,
            segments_kept: self.segments_kept,
            ..WriteSettings::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use shared_types::{EstState, Truth};

    use super::write::{files, segment_name, Compression, CURRENT};
    use super::*;

    fn tmp(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("sw-rec-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn est(cycle: u64) -> EstState {
        let mut e = EstState::default();
        e.header.cycle = cycle;
        e.theta = [cycle as f64 * 1e-3, -0.5, 0.25];
        e
    }

    fn context() -> Vec<write::Metadata> {
        let mut m = BTreeMap::new();
        m.insert("toml".to_string(), "[run]\nduration_s = 1.0\n".to_string());
        vec![("launch".to_string(), m)]
    }

    #[test]
    fn what_is_written_reads_back_with_its_context_and_logs() {
        let d = tmp("rt");
        let mut w = RunWriter::create(&d, WriteSettings::default(), context()).unwrap();
        for k in 0..2500u64 {
            let t = 1_000_000_000 + k * 1_000_000;
            w.push(&est(k), t, t).unwrap();
            if k % 2 == 0 {
                w.push(&Truth::default(), t, t).unwrap();
            }
        }
        w.log(LogLevel::Warning, "controller", "restarted", 1_500_000_000)
            .unwrap();
        w.finish().unwrap();
        let r = read_dir(&d, &Channel::ALL).unwrap();
        assert_eq!(r.est.len(), 2500);
        assert_eq!(r.truth.len(), 1250);
        assert_eq!(r.est[7].sample, est(7));
        assert_eq!(r.est[7].log_ns, 1_007_000_000);
        assert_eq!(r.metadata["launch"]["toml"], context()[0].1["toml"]);
        assert_eq!(r.logs.len(), 1);
        assert_eq!(r.logs[0].level, LogLevel::Warning);
        assert_eq!(r.logs[0].name, "controller");
        assert!(r.damage().is_empty());
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn files_rotate_by_time_each_complete_and_the_oldest_go() {
        let d = tmp("rot");
        let s = WriteSettings {
            compression: Compression::None,
            segment_ns: 2_000_000_000,
            segments_kept: 2,
            ..WriteSettings::default()
        };
        let mut w = RunWriter::create(&d, s, context()).unwrap();
        for k in 0..9000u64 {
            w.push(&est(k), k * 1_000_000, k * 1_000_000).unwrap();
        }
        let c = w.finish().unwrap();
        assert!(c.rotations >= 3, "{c:?}");
        let fs = files(&d);
        assert_eq!(fs.len(), 3, "{fs:?}"); // two kept and run.mcap
        for f in &fs {
            let r = read::read_file(f, &Channel::ALL).unwrap();
            assert!(r.damage().is_empty(), "{f:?}");
            assert!(r.metadata.contains_key("launch"), "{f:?}");
            assert!(!r.est.is_empty());
        }
        // the newest files hold the end, in order
        let r = read_dir(&d, &Channel::ALL).unwrap();
        assert_eq!(r.est.last().unwrap().sample.header.cycle, 8999);
        let cycles: Vec<u64> = r.est.iter().map(|e| e.sample.header.cycle).collect();
        assert!(cycles.windows(2).all(|w| w[1] == w[0] + 1));
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_cut_file_reads_to_the_cut_and_is_recovered_by_the_next_writer() {
        let d = tmp("cut");
        let mut w = RunWriter::create(&d, WriteSettings::default(), context()).unwrap();
        for k in 0..3500u64 {
            w.push(&est(k), k * 1_000_000, k * 1_000_000).unwrap();
        }
        w.flush().unwrap();
        // the recorder killed: the file as it is on disk, cut in a chunk
        let cur = d.join(CURRENT);
        let bytes = std::fs::read(&cur).unwrap();
        std::mem::forget(w);
        std::fs::write(&cur, &bytes[..bytes.len() * 2 / 3]).unwrap();
        let r = read_dir(&d, &Channel::ALL).unwrap();
        let dmg = r.damage();
        assert_eq!(dmg.len(), 1);
        assert!(
            dmg[0].contains("run.mcap") && dmg[0].contains("after"),
            "{dmg:?}"
        );
        let read_before = r.est.len();
        assert!((1000..3500).contains(&read_before), "{read_before}");
        // a new writer makes it whole as run-0001.mcap and goes on
        let w = RunWriter::create(&d, WriteSettings::default(), context()).unwrap();
        w.finish().unwrap();
        let r = read::read_file(&d.join(segment_name(1)), &Channel::ALL).unwrap();
        assert!(r.damage().is_empty());
        assert_eq!(r.est.len(), read_before);
        assert!(
            r.logs.iter().any(|l| l.message.contains("cut")),
            "{:?}",
            r.logs
        );
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn damage_anywhere_is_an_answer_never_a_crash() {
        let d = tmp("fuzz");
        let mut w = RunWriter::create(&d, WriteSettings::default(), context()).unwrap();
        for k in 0..2500u64 {
            w.push(&est(k), k * 1_000_000, k * 1_000_000).unwrap();
            w.push(&Truth::default(), k * 1_000_000, k * 1_000_000)
                .unwrap();
        }
        w.finish().unwrap();
        let good = std::fs::read(d.join(CURRENT)).unwrap();
        let step = (good.len() / 97).max(1);
        for at in (0..good.len()).step_by(step) {
            for pattern in [0xffu8, 0x5a, 0x00] {
                let mut bad = good.clone();
                for b in &mut bad[at..(at + 12).min(good.len())] {
                    *b = if pattern == 0 { 0 } else { *b ^ pattern };
                }
                std::fs::write(d.join(CURRENT), &bad).unwrap();
                // Ok with damage named, or a refusal: both are answers
                match read_dir(&d, &Channel::ALL) {
                    Ok(r) => assert!(r.est.len() <= 2500),
                    Err(e) => assert!(e.to_string().contains("run.mcap"), "{e}"),
                }
            }
        }
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn foreign_and_broken_files_are_refused_by_name() {
        let d = tmp("bad");
        std::fs::write(d.join(CURRENT), b"time,alpha\n0,1\n").unwrap();
        let e = read_dir(&d, &Channel::ALL).unwrap_err().to_string();
        assert!(
            e.contains("run.mcap") && e.contains("not an MCAP file"),
            "{e}"
        );
        // an MCAP file of someone else's
        let f = std::fs::File::create(d.join(CURRENT)).unwrap();
        let mut w = mcap::Writer::new(std::io::BufWriter::new(f)).unwrap();
        let s = w
            .add_schema("geometry_msgs/msg/Point", "ros2msg", b"float64 x")
            .unwrap();
        let c = w.add_channel(s, "/point", "cdr", &BTreeMap::new()).unwrap();
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: c,
                sequence: 0,
                log_time: 0,
                publish_time: 0,
            },
            &[0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0],
        )
        .unwrap();
        w.finish().unwrap();
        drop(w);
        let e = read_dir(&d, &Channel::ALL).unwrap_err().to_string();
        assert!(e.contains("none of stillwater's channels"), "{e}");
        let _ = std::fs::remove_dir_all(&d);
    }
}
