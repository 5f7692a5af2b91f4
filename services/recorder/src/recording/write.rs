//! [`RunWriter`]: a run's recording, `RUN_DIR/run.mcap`, rotated into
//! `run-0001.mcap`, `run-0002.mcap`, ... by size or time.
//!
//! Every file stands on its own: it begins with the run's context (the
//! metadata records: the launch file, the build, the machine, the clock,
//! the real-time settings once known) and the schemas and channels, and a
//! closed file ends with its summary and index. Chunks are finished (and
//! the file flushed) every `flush_every_ns` of log time, so a recorder
//! killed mid-run loses at most that much; the file it leaves has every
//! earlier chunk intact (the reader reads it up to the cut, and the next
//! recorder instance rewrites it as a complete file, [`recover`]).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::log::{LogLevel, LOG_SCHEMA, LOG_SCHEMA_NAME, LOG_TOPIC};
use super::read::{self, Item};
use super::schema::{encode, Channel, Recorded, MESSAGE_ENCODING, SCHEMA_ENCODING};

/// A cut `run.mcap` found at a start is rewritten complete up to this size
/// (about a second to read and write again); a bigger one is kept as it is,
/// readable up to its cut.
pub const RECOVER_MAX_BYTES: u64 = 256 << 20;

/// The current file of a recording.
pub const CURRENT: &str = "run.mcap";

/// The rotated file `run-NNNN.mcap`.
pub fn segment_name(index: u32) -> String {
    format!("run-{index:04}.mcap")
}

/// The index of rotated file `name`, if it is one.
pub fn segment_index(name: &str) -> Option<u32> {
    name.strip_prefix("run-")?
        .strip_suffix(".mcap")?
        .parse::<u32>()
        .ok()
}

/// Whether `name` is a file of a recording (`run.mcap`, `run-NNNN.mcap`).
pub fn is_recording_file(name: &str) -> bool {
    name == CURRENT || segment_index(name).is_some()
}

/// Removes the recording in `dir` (before a new run into the same place).
pub fn remove_all(dir: &Path) -> std::io::Result<()> {
    for p in files(dir) {
        std::fs::remove_file(p)?;
    }
    Ok(())
}

/// The files of the recording in `dir`, oldest first: the rotated ones in
/// index order, then `run.mcap`.
pub fn files(dir: &Path) -> Vec<PathBuf> {
    let mut idx: Vec<u32> = std::fs::read_dir(dir)
        .map(|rd| {
            rd.flatten()
                .filter_map(|e| segment_index(&e.file_name().to_string_lossy()))
                .collect()
        })
        .unwrap_or_default();
    idx.sort_unstable();
    let mut v: Vec<PathBuf> = idx.iter().map(|&i| dir.join(segment_name(i))).collect();
    let cur = dir.join(CURRENT);
    if cur.exists() {
        v.push(cur);
    }
    v
}

/// How chunks are compressed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Compression {
    None,
    #[default]
    Zstd,
}

impl Compression {
    fn mcap(self) -> Option<mcap::Compression> {
        match self {
            Compression::None => None,
            Compression::Zstd => Some(mcap::Compression::Zstd),
        }
    }
}

/// How a recording is written.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WriteSettings {
    pub compression: Compression,
    /// A chunk is finished at this many bytes before compression...
    pub chunk_bytes: u64,
    /// ... or this much log time after it began, and the file flushed:
    /// the most a killed recorder loses (ns).
    pub flush_every_ns: u64,
    /// The current file is rotated at this size (0: never by size)...
    pub segment_bytes: u64,
    /// ... or this much log time after its first message (0: never by time).
    pub segment_ns: u64,
    /// Rotated files kept, the newest (0: all).
    pub segments_kept: u32,
}

impl Default for WriteSettings {
    fn default() -> Self {
        WriteSettings {
            compression: Compression::Zstd,
            chunk_bytes: 4 << 20,
            flush_every_ns: 1_000_000_000,
            segment_bytes: 0,
            segment_ns: 0,
            segments_kept: 0,
        }
    }
}

/// A metadata record: its name and its key-value pairs.
pub type Metadata = (String, BTreeMap<String, String>);

/// What went wrong writing a recording.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    #[error("{path}: {source}")]
    Mcap {
        path: PathBuf,
        #[source]
        source: mcap::McapError,
    },
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

/// What a recording holds so far.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct WriteCounters {
    /// Messages per channel (in the order of [`Channel::ALL`]).
    pub messages: [u64; Channel::COUNT],
    /// Log messages.
    pub logs: u64,
    /// Files closed by rotation.
    pub rotations: u32,
    /// Rotated files removed (beyond `segments_kept`).
    pub removed: u32,
    /// Bytes of the files closed so far, and of the current one at its last flush.
    pub bytes: u64,
}

/// The slot of `/log` after the sample channels.
const LOG_SLOT: usize = Channel::COUNT;

struct OpenFile {
    w: mcap::Writer<BufWriter<File>>,
    ids: [u16; Channel::COUNT],
    log_id: u16,
    /// Per channel, then `/log`'s.
    seq: [u32; Channel::COUNT + 1],
    /// Log time of the first message of the file and of the open chunk.
    first_ns: Option<u64>,
    chunk_ns: Option<u64>,
    /// Bytes at the last flush.
    flushed_bytes: u64,
}

/// A run's recording being written.
pub struct RunWriter {
    dir: PathBuf,
    settings: WriteSettings,
    context: Vec<Metadata>,
    file: Option<OpenFile>,
    next_index: u32,
    closed_bytes: u64,
    buf: Vec<u8>,
    counters: WriteCounters,
}

impl RunWriter {
    /// A recording in `dir`, with `context` at the start of every file.
    /// A `run.mcap` already there (the recording of an earlier instance
    /// of the recorder, cut when it was killed) becomes the next rotated
    /// file, rewritten complete ([`recover`]) if it is at most
    /// [`RECOVER_MAX_BYTES`], else as it is; the recording goes on in a
    /// new `run.mcap`.
    pub fn create(
        dir: &Path,
        settings: WriteSettings,
        context: Vec<Metadata>,
    ) -> Result<Self, WriteError> {
        let next_index = files(dir)
            .iter()
            .filter_map(|p| segment_index(&p.file_name()?.to_string_lossy()))
            .max()
            .map_or(1, |i| i + 1);
        let mut w = RunWriter {
            dir: dir.to_path_buf(),
            settings,
            context,
            file: None,
            next_index,
            closed_bytes: 0,
            buf: Vec::with_capacity(512),
            counters: WriteCounters::default(),
        };
        let cur = dir.join(CURRENT);
        if cur.exists() {
            let to = w.take_segment_name();
            // a big file is kept as it is (readable up to its cut): its
            // rewrite would hold up the recorder's start
            let small = std::fs::metadata(&cur).is_ok_and(|m| m.len() <= RECOVER_MAX_BYTES);
            let r = if small {
                recover(&cur, &to)
            } else {
                Err(WriteError::Io {
                    path: cur.clone(),
                    source: std::io::Error::other("too big to rewrite at a start"),
                })
            };
            if r.is_err() {
                // what cannot be rewritten is kept as it was
                std::fs::rename(&cur, &to).map_err(|source| WriteError::Io {
                    path: cur.clone(),
                    source,
                })?;
            }
        }
        w.open_file()?;
        Ok(w)
    }

    fn take_segment_name(&mut self) -> PathBuf {
        let p = self.dir.join(segment_name(self.next_index));
        self.next_index += 1;
        p
    }

    fn path(&self) -> PathBuf {
        self.dir.join(CURRENT)
    }

    fn mcap_err(&self, source: mcap::McapError) -> WriteError {
        WriteError::Mcap {
            path: self.path(),
            source,
        }
    }

    fn open_file(&mut self) -> Result<(), WriteError> {
        let path = self.path();
        let f = File::create(&path).map_err(|source| WriteError::Io {
            path: path.clone(),
            source,
        })?;
        let s = &self.settings;
        let opts = mcap::WriteOptions::new()
            .compression(s.compression.mcap())
            .chunk_size(Some(s.chunk_bytes))
            // compress in the recorder's own thread, not a pool of one per core
            .compression_threads(0)
            .profile("")
            .library(concat!("stillwater ", env!("CARGO_PKG_VERSION")));
        let mut w = opts
            .create(BufWriter::with_capacity(1 << 20, f))
            .map_err(|e| self.mcap_err(e))?;
        for (name, map) in &self.context {
            w.write_metadata(&mcap::records::Metadata {
                name: name.clone(),
                metadata: map.clone(),
            })
            .map_err(|e| self.mcap_err(e))?;
        }
        let mut ids = [0u16; Channel::COUNT];
        for c in Channel::ALL {
            let schema = w
                .add_schema(c.schema_name(), SCHEMA_ENCODING, c.schema_text().as_bytes())
                .map_err(|e| self.mcap_err(e))?;
            let mut meta = BTreeMap::new();
            meta.insert("service".to_string(), format!("stillwater{}", c.topic()));
            ids[c.index()] = w
                .add_channel(schema, c.topic(), MESSAGE_ENCODING, &meta)
                .map_err(|e| self.mcap_err(e))?;
        }
        let log_schema = w
            .add_schema(LOG_SCHEMA_NAME, "jsonschema", LOG_SCHEMA.as_bytes())
            .map_err(|e| self.mcap_err(e))?;
        let log_id = w
            .add_channel(log_schema, LOG_TOPIC, "json", &BTreeMap::new())
            .map_err(|e| self.mcap_err(e))?;
        self.file = Some(OpenFile {
            w,
            ids,
            log_id,
            seq: [0; Channel::COUNT + 1],
            first_ns: None,
            chunk_ns: None,
            flushed_bytes: 0,
        });
        Ok(())
    }

    /// A metadata record now, and at the start of every later file.
    pub fn add_metadata(
        &mut self,
        name: &str,
        map: BTreeMap<String, String>,
    ) -> Result<(), WriteError> {
        let rec = mcap::records::Metadata {
            name: name.to_string(),
            metadata: map.clone(),
        };
        self.context.push((name.to_string(), map));
        let r = match self.file.as_mut() {
            Some(f) => f.w.write_metadata(&rec),
            None => Ok(()),
        };
        r.map_err(|e| self.mcap_err(e))
    }

    /// `sample` as its channel's next message, logged at `log_ns` and
    /// published at `publish_ns` (both ns since the Unix epoch).
    pub fn push<T: Recorded>(
        &mut self,
        sample: &T,
        log_ns: u64,
        publish_ns: u64,
    ) -> Result<(), WriteError> {
        self.push_on(T::CHANNEL, sample, log_ns, publish_ns)
    }

    /// The same for the standby chain's sample of the same service
    /// ([`Channel::standby`]); a sample of a service the standby chain does
    /// not publish is not written.
    pub fn push_standby<T: Recorded>(
        &mut self,
        sample: &T,
        log_ns: u64,
        publish_ns: u64,
    ) -> Result<(), WriteError> {
        match T::CHANNEL.standby() {
            Some(c) => self.push_on(c, sample, log_ns, publish_ns),
            None => Ok(()),
        }
    }

    fn push_on<T: Recorded>(
        &mut self,
        channel: Channel,
        sample: &T,
        log_ns: u64,
        publish_ns: u64,
    ) -> Result<(), WriteError> {
        encode(sample, &mut self.buf);
        let c = channel.index();
        self.write_raw(c, log_ns, publish_ns)?;
        self.counters.messages[c] += 1;
        Ok(())
    }

    /// A log message on `/log`: `name` is the process it concerns.
    pub fn log(
        &mut self,
        level: LogLevel,
        name: &str,
        message: &str,
        log_ns: u64,
    ) -> Result<(), WriteError> {
        self.buf = log_json(level, name, message, log_ns);
        self.write_raw(LOG_SLOT, log_ns, log_ns)?;
        self.counters.logs += 1;
        Ok(())
    }

    /// `self.buf` on channel slot `slot` (11: the log).
    fn write_raw(&mut self, slot: usize, log_ns: u64, publish_ns: u64) -> Result<(), WriteError> {
        self.maybe_flush(log_ns)?;
        let Some(f) = self.file.as_mut() else {
            return Ok(());
        };
        let channel_id = if slot == LOG_SLOT {
            f.log_id
        } else {
            f.ids[slot]
        };
        f.seq[slot] = f.seq[slot].wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: f.seq[slot],
            log_time: log_ns,
            publish_time: publish_ns,
        };
        f.first_ns.get_or_insert(log_ns);
        f.chunk_ns.get_or_insert(log_ns);
        let r = f.w.write_to_known_channel(&header, &self.buf);
        r.map_err(|e| self.mcap_err(e))
    }

    /// Finishes the open chunk and flushes the file once it spans
    /// `flush_every_ns`; then rotates the file if it is due.
    fn maybe_flush(&mut self, log_ns: u64) -> Result<(), WriteError> {
        let due = self.file.as_ref().is_some_and(|f| {
            f.chunk_ns
                .is_some_and(|t| log_ns.saturating_sub(t) >= self.settings.flush_every_ns)
        });
        if due {
            self.flush()?;
            let s = self.settings;
            let rotate = self.file.as_ref().is_some_and(|f| {
                (s.segment_bytes > 0 && f.flushed_bytes >= s.segment_bytes)
                    || (s.segment_ns > 0
                        && f.first_ns
                            .is_some_and(|t| log_ns.saturating_sub(t) >= s.segment_ns))
            });
            if rotate {
                self.rotate()?;
            }
        }
        Ok(())
    }

    /// Finishes the open chunk and writes everything to the file.
    pub fn flush(&mut self) -> Result<(), WriteError> {
        let path = self.path();
        let Some(f) = self.file.as_mut() else {
            return Ok(());
        };
        let r = f.w.flush();
        f.chunk_ns = None;
        r.map_err(|source| WriteError::Mcap {
            path: path.clone(),
            source,
        })?;
        f.flushed_bytes = std::fs::metadata(&path).map_or(f.flushed_bytes, |m| m.len());
        self.counters.bytes = self.closed_bytes + f.flushed_bytes;
        Ok(())
    }

    /// Closes `run.mcap` as the next `run-NNNN.mcap` and opens a new one.
    fn rotate(&mut self) -> Result<(), WriteError> {
        self.close_file()?;
        let to = self.take_segment_name();
        let from = self.path();
        std::fs::rename(&from, &to).map_err(|source| WriteError::Io { path: from, source })?;
        self.counters.rotations += 1;
        if self.settings.segments_kept > 0 {
            let segs: Vec<PathBuf> = files(&self.dir)
                .into_iter()
                .filter(|p| p.file_name().is_some_and(|n| n != CURRENT))
                .collect();
            let excess = segs
                .len()
                .saturating_sub(self.settings.segments_kept as usize);
            for p in &segs[..excess] {
                if std::fs::remove_file(p).is_ok() {
                    self.counters.removed += 1;
                }
            }
        }
        self.open_file()
    }

    fn close_file(&mut self) -> Result<(), WriteError> {
        let path = self.path();
        if let Some(mut f) = self.file.take() {
            f.w.finish().map_err(|source| WriteError::Mcap {
                path: path.clone(),
                source,
            })?;
            drop(f);
            self.closed_bytes += std::fs::metadata(&path).map_or(0, |m| m.len());
            self.counters.bytes = self.closed_bytes;
        }
        Ok(())
    }

    /// What was written so far.
    pub fn counters(&self) -> WriteCounters {
        self.counters
    }

    /// Closes the current file (its summary and index written).
    pub fn finish(mut self) -> Result<WriteCounters, WriteError> {
        self.close_file()?;
        Ok(self.counters)
    }
}

impl Drop for RunWriter {
    fn drop(&mut self) {
        // a writer dropped on an error path still leaves a complete file
        let _ = self.close_file();
    }
}

/// Rewrites the recording `from`, possibly cut mid-record (its recorder
/// was killed), as the complete file `to` with everything readable in it
/// and, if it was cut, a warning on `/log` saying where; removes `from`.
pub fn recover(from: &Path, to: &Path) -> Result<(), WriteError> {
    let bytes = std::fs::read(from).map_err(|source| WriteError::Io {
        path: from.to_path_buf(),
        source,
    })?;
    let file = File::create(to).map_err(|source| WriteError::Io {
        path: to.to_path_buf(),
        source,
    })?;
    let mcap_err = |source| WriteError::Mcap {
        path: to.to_path_buf(),
        source,
    };
    let mut w = mcap::WriteOptions::new()
        .compression_threads(0)
        .create(BufWriter::new(file))
        .map_err(mcap_err)?;
    // old channel id -> new
    let mut channels: BTreeMap<u16, u16> = BTreeMap::new();
    let mut log_id: Option<u16> = None;
    let mut failed: Option<mcap::McapError> = None;
    let end = read::scan(&bytes, |item| {
        if failed.is_some() {
            return;
        }
        let r = match item {
            Item::Metadata(name, metadata) => {
                w.write_metadata(&mcap::records::Metadata { name, metadata })
            }
            Item::Channel(c) => w
                .add_schema(&c.schema_name, &c.schema_encoding, &c.schema_data)
                .and_then(|schema| {
                    w.add_channel(schema, &c.topic, &c.message_encoding, &BTreeMap::new())
                })
                .map(|id| {
                    if c.topic == LOG_TOPIC {
                        log_id = Some(id);
                    }
                    channels.insert(c.id, id);
                }),
            Item::Message(m) => match channels.get(&m.channel) {
                Some(&channel_id) => w.write_to_known_channel(
                    &mcap::records::MessageHeader {
                        channel_id,
                        sequence: m.sequence,
                        log_time: m.log_ns,
                        publish_time: m.publish_ns,
                    },
                    m.data,
                ),
                None => Ok(()),
            },
        };
        if let Err(e) = r {
            failed = Some(e);
        }
    });
    if let Some(e) = failed {
        return Err(mcap_err(e));
    }
    if let Some(cut) = &end.damage {
        let id = match log_id {
            Some(id) => id,
            None => {
                let schema = w
                    .add_schema(LOG_SCHEMA_NAME, "jsonschema", LOG_SCHEMA.as_bytes())
                    .map_err(mcap_err)?;
                w.add_channel(schema, LOG_TOPIC, "json", &BTreeMap::new())
                    .map_err(mcap_err)?
            }
        };
        let t = end.last_log_ns.unwrap_or(0);
        let data = log_json(
            LogLevel::Warning,
            "recorder",
            &format!(
                "the recording was cut here, {cut}: what came after is lost \
                 (at most the recorder's flush interval)"
            ),
            t,
        );
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: id,
                sequence: 0,
                log_time: t,
                publish_time: t,
            },
            &data,
        )
        .map_err(mcap_err)?;
    }
    w.finish().map_err(mcap_err)?;
    drop(w);
    std::fs::remove_file(from).map_err(|source| WriteError::Io {
        path: from.to_path_buf(),
        source,
    })?;
    Ok(())
}

/// A `foxglove.Log` message as JSON.
fn log_json(level: LogLevel, name: &str, message: &str, log_ns: u64) -> Vec<u8> {
    let v = serde_json::json!({
        "timestamp": { "sec": log_ns / 1_000_000_000, "nsec": log_ns % 1_000_000_000 },
        "level": level as u8,
        "message": message,
        "name": name,
        "file": "",
        "line": 0,
    });
    // a Value always serialises
    serde_json::to_vec(&v).unwrap_or_default()
}
