//! Reading a recording back: [`scan`] walks one file's records (every
//! chunk decompressed, the end of a cut file tolerated), [`read_dir`]
//! decodes a run's files into typed samples.
//!
//! A file that is not MCAP, or an MCAP file without stillwater's channels,
//! or whose schemas are not this build's, is refused with an error naming
//! it. A file cut mid-record (its recorder was killed) or damaged (a chunk
//! whose CRC fails) is read up to the damage, which is reported with its
//! place ([`FileRead::damage`]): the caller decides whether that is enough.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use shared_types::{
    EstState, HeadingSample, OpCommand, OpStatus, PlantSnapshot, RawHw, SenseSample, Stats,
    TorqueCmd, Truth, WinchCmd,
};

use super::log::{LogLevel, LogLine, LOG_TOPIC};
use super::schema::{decode, Channel, DecodeError, Recorded, MESSAGE_ENCODING};

/// A channel as the file declares it.
#[derive(Debug, Clone)]
pub struct ChannelInfo {
    pub id: u16,
    pub topic: String,
    pub message_encoding: String,
    pub schema_name: String,
    pub schema_encoding: String,
    pub schema_data: Vec<u8>,
}

/// A message as the file holds it.
#[derive(Debug, Clone)]
pub struct RawMessage<'a> {
    pub channel: u16,
    pub sequence: u32,
    pub log_ns: u64,
    pub publish_ns: u64,
    pub data: &'a [u8],
}

/// One record of interest, in file order.
#[derive(Debug)]
pub enum Item<'a> {
    Metadata(String, BTreeMap<String, String>),
    /// The first record of each channel.
    Channel(ChannelInfo),
    Message(RawMessage<'a>),
}

/// How a [`scan`] ended.
#[derive(Debug, Clone, Default)]
pub struct ScanEnd {
    /// Messages read.
    pub messages: u64,
    /// Log time of the last message read (ns since the Unix epoch).
    pub last_log_ns: Option<u64>,
    /// Where and why reading stopped before the end; `None`: read whole.
    pub damage: Option<String>,
    /// The file does not even begin as MCAP.
    pub not_mcap: bool,
}

/// Walks the records of the MCAP file `bytes`, every chunk decompressed,
/// handing `f` its metadata, each channel once (at its first record) and
/// every message. Stops at the first damage and says where.
pub fn scan(bytes: &[u8], mut f: impl FnMut(Item<'_>)) -> ScanEnd {
    let mut end = ScanEnd::default();
    if bytes.len() < 8 || &bytes[..8] != mcap::MAGIC {
        end.not_mcap = true;
        end.damage = Some("it does not begin with the MCAP magic bytes".into());
        return end;
    }
    // Every chunk's CRC is checked before any record in it is parsed, and
    // no record or chunk may claim more than MAX_CHUNK_BYTES: a damaged
    // length field cannot make the reader allocate what it says.
    let opts = mcap::sans_io::LinearReaderOptions::default()
        .with_skip_end_magic(true)
        .with_prevalidate_chunk_crcs(true)
        .with_record_length_limit(MAX_CHUNK_BYTES);
    let mut reader = mcap::sans_io::LinearReader::new_with_options(opts);
    let mut rest = bytes;
    let mut st = ScanState::default();
    while let Some(ev) = reader.next_event() {
        let what = match ev {
            Ok(mcap::sans_io::LinearReadEvent::ReadRequest(need)) => {
                let n = need.min(rest.len());
                reader.insert(n).copy_from_slice(&rest[..n]);
                reader.notify_read(n);
                rest = &rest[n..];
                continue;
            }
            Ok(mcap::sans_io::LinearReadEvent::Record { data, opcode }) => {
                match mcap::read::parse_record(opcode, data) {
                    Ok(r) => {
                        st.record(r, &mut end, &mut f);
                        continue;
                    }
                    Err(e) => e.to_string(),
                }
            }
            Err(e) => e.to_string(),
        };
        if !st.data_ended {
            let read = bytes.len() - rest.len();
            let at = format!("in its first {read} of {} bytes", bytes.len());
            end.damage = Some(match end.last_log_ns {
                Some(t) => format!(
                    "after {} messages, the last logged at {}, {at}: {what}",
                    end.messages,
                    fmt_unix_ns(t)
                ),
                None => format!("before its first message, {at}: {what}"),
            });
        }
        break;
    }
    end
}

/// The largest chunk a reader decompresses (bytes): far above what the
/// recorder writes (`WriteSettings::chunk_bytes`), low enough that a
/// damaged size field cannot exhaust the memory.
const MAX_CHUNK_BYTES: usize = 1 << 30;

/// What a scan has learnt of the file so far.
#[derive(Default)]
struct ScanState {
    schemas: BTreeMap<u16, (String, String, Vec<u8>)>,
    seen: BTreeMap<u16, ()>,
    data_ended: bool,
}

impl ScanState {
    fn record(
        &mut self,
        r: mcap::records::Record<'_>,
        end: &mut ScanEnd,
        f: &mut impl FnMut(Item<'_>),
    ) {
        match r {
            mcap::records::Record::Schema { header, data } => {
                self.schemas
                    .entry(header.id)
                    .or_insert_with(|| (header.name, header.encoding, data.into_owned()));
            }
            mcap::records::Record::Channel(c) if self.seen.insert(c.id, ()).is_none() => {
                let (schema_name, schema_encoding, schema_data) =
                    self.schemas.get(&c.schema_id).cloned().unwrap_or_default();
                f(Item::Channel(ChannelInfo {
                    id: c.id,
                    topic: c.topic,
                    message_encoding: c.message_encoding,
                    schema_name,
                    schema_encoding,
                    schema_data,
                }));
            }
            mcap::records::Record::Message { header, data } => {
                end.messages += 1;
                end.last_log_ns = Some(header.log_time);
                f(Item::Message(RawMessage {
                    channel: header.channel_id,
                    sequence: header.sequence,
                    log_ns: header.log_time,
                    publish_ns: header.publish_time,
                    data: &data,
                }));
            }
            mcap::records::Record::Metadata(m) if !self.data_ended => {
                f(Item::Metadata(m.name, m.metadata))
            }
            mcap::records::Record::DataEnd(_) => self.data_ended = true,
            _ => {}
        }
    }
}

/// `t` (ns since the Unix epoch) as RFC 3339 UTC.
pub fn fmt_unix_ns(t: u64) -> String {
    let st = std::time::UNIX_EPOCH + std::time::Duration::from_nanos(t);
    humantime::format_rfc3339_millis(st).to_string()
}

/// A sample with the times of its message.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rec<T> {
    /// ns since the Unix epoch.
    pub log_ns: u64,
    pub publish_ns: u64,
    pub sample: T,
}

/// One file as read.
#[derive(Debug, Clone, PartialEq)]
pub struct FileRead {
    pub path: PathBuf,
    pub messages: u64,
    /// Where and why it could not be read whole (a cut or damaged file).
    pub damage: Option<String>,
}

/// A run's recording, decoded.
#[derive(Debug, Default)]
pub struct Recording {
    pub files: Vec<FileRead>,
    /// The metadata records by name (the last of each name).
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    pub raw: Vec<Rec<RawHw>>,
    pub heading: Vec<Rec<HeadingSample>>,
    pub truth: Vec<Rec<Truth>>,
    pub sense: Vec<Rec<SenseSample>>,
    pub est: Vec<Rec<EstState>>,
    pub torque: Vec<Rec<TorqueCmd>>,
    pub cmd: Vec<Rec<WinchCmd>>,
    pub state: Vec<Rec<PlantSnapshot>>,
    pub op_command: Vec<Rec<OpCommand>>,
    pub op_status: Vec<Rec<OpStatus>>,
    pub stats: Vec<Rec<Stats>>,
    /// The standby chain's (empty without it).
    pub est_b: Vec<Rec<EstState>>,
    pub torque_b: Vec<Rec<TorqueCmd>>,
    pub cmd_b: Vec<Rec<WinchCmd>>,
    pub logs: Vec<LogLine>,
}

impl Recording {
    /// Messages per channel (in the order of [`Channel::ALL`]).
    pub fn counts(&self) -> [usize; Channel::COUNT] {
        [
            self.raw.len(),
            self.heading.len(),
            self.truth.len(),
            self.sense.len(),
            self.est.len(),
            self.torque.len(),
            self.cmd.len(),
            self.state.len(),
            self.op_command.len(),
            self.op_status.len(),
            self.stats.len(),
            self.est_b.len(),
            self.torque_b.len(),
            self.cmd_b.len(),
        ]
    }

    /// The damage of every file, "FILE: where", if any was not read whole.
    pub fn damage(&self) -> Vec<String> {
        self.files
            .iter()
            .filter_map(|f| {
                f.damage
                    .as_ref()
                    .map(|d| format!("{}: {d}", f.path.display()))
            })
            .collect()
    }
}

/// Why a recording cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    #[error("{0}: no recording here (no run.mcap or run-NNNN.mcap)")]
    NoRecording(PathBuf),
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: not an MCAP file ({detail})")]
    NotMcap { path: PathBuf, detail: String },
    #[error("{path}: not a recording of this stillwater: {detail}")]
    Foreign { path: PathBuf, detail: String },
    #[error("{path}: message {index} of {topic}: {source}")]
    Decode {
        path: PathBuf,
        topic: &'static str,
        index: u64,
        #[source]
        source: DecodeError,
    },
}

/// Every file of the recording in `dir` ([`super::write::files`]), oldest
/// first, the channels in `channels` decoded (all: [`Channel::ALL`]).
pub fn read_dir(dir: &Path, channels: &[Channel]) -> Result<Recording, ReadError> {
    let files = super::write::files(dir);
    if files.is_empty() {
        return Err(ReadError::NoRecording(dir.to_path_buf()));
    }
    let mut rec = Recording::default();
    for p in &files {
        read_into(p, channels, &mut rec)?;
    }
    Ok(rec)
}

/// One file, `path`, into `rec`.
pub fn read_file(path: &Path, channels: &[Channel]) -> Result<Recording, ReadError> {
    let mut rec = Recording::default();
    read_into(path, channels, &mut rec)?;
    Ok(rec)
}

fn push<T: Recorded>(v: &mut Vec<Rec<T>>, m: &RawMessage<'_>) -> Result<(), DecodeError> {
    v.push(Rec {
        log_ns: m.log_ns,
        publish_ns: m.publish_ns,
        sample: decode::<T>(m.data)?,
    });
    Ok(())
}

fn read_into(path: &Path, wanted: &[Channel], rec: &mut Recording) -> Result<(), ReadError> {
    let bytes = std::fs::read(path).map_err(|source| ReadError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    // by channel id: which of ours (None: the log), or not ours at all
    let mut ids: BTreeMap<u16, Option<Channel>> = BTreeMap::new();
    let mut ours = false;
    let mut foreign: Option<String> = None;
    let mut failed: Option<ReadError> = None;
    let mut index = [0u64; Channel::COUNT];
    let end = scan(&bytes, |item| {
        if failed.is_some() || foreign.is_some() {
            return;
        }
        match item {
            Item::Metadata(name, map) => {
                rec.metadata.insert(name, map);
            }
            Item::Channel(c) => {
                if c.topic == LOG_TOPIC {
                    ids.insert(c.id, None);
                } else if let Some(ch) = Channel::of_topic(&c.topic) {
                    ours = true;
                    if c.schema_name != ch.schema_name()
                        || c.message_encoding != MESSAGE_ENCODING
                        || c.schema_data != ch.schema_text().as_bytes()
                    {
                        foreign = Some(format!(
                            "the schema of {} ({}, {}) is not this build's: recorded by another version",
                            c.topic, c.schema_name, c.message_encoding
                        ));
                        return;
                    }
                    if wanted.contains(&ch) {
                        ids.insert(c.id, Some(ch));
                    }
                }
            }
            Item::Message(m) => {
                let Some(&ch) = ids.get(&m.channel) else {
                    return;
                };
                let Some(ch) = ch else {
                    rec.logs.extend(log_line(m.data, m.log_ns));
                    return;
                };
                let r = match ch {
                    Channel::Raw => push(&mut rec.raw, &m),
                    Channel::Heading => push(&mut rec.heading, &m),
                    Channel::Truth => push(&mut rec.truth, &m),
                    Channel::Sense => push(&mut rec.sense, &m),
                    Channel::Est => push(&mut rec.est, &m),
                    Channel::Torque => push(&mut rec.torque, &m),
                    Channel::Cmd => push(&mut rec.cmd, &m),
                    Channel::State => push(&mut rec.state, &m),
                    Channel::OpCommand => push(&mut rec.op_command, &m),
                    Channel::OpStatus => push(&mut rec.op_status, &m),
                    Channel::Stats => push(&mut rec.stats, &m),
                    Channel::EstB => push(&mut rec.est_b, &m),
                    Channel::TorqueB => push(&mut rec.torque_b, &m),
                    Channel::CmdB => push(&mut rec.cmd_b, &m),
                };
                if let Err(source) = r {
                    failed = Some(ReadError::Decode {
                        path: path.to_path_buf(),
                        topic: ch.topic(),
                        index: index[ch.index()],
                        source,
                    });
                }
                index[ch.index()] += 1;
            }
        }
    });
    if let Some(e) = failed {
        return Err(e);
    }
    if let Some(detail) = foreign {
        return Err(ReadError::Foreign {
            path: path.to_path_buf(),
            detail,
        });
    }
    if end.not_mcap {
        return Err(ReadError::NotMcap {
            path: path.to_path_buf(),
            detail: end.damage.unwrap_or_default(),
        });
    }
    if !ours && end.damage.is_none() {
        return Err(ReadError::Foreign {
            path: path.to_path_buf(),
            detail: "it has none of stillwater's channels (/hw/truth, /est/state, ...)".into(),
        });
    }
    rec.files.push(FileRead {
        path: path.to_path_buf(),
        messages: end.messages,
        damage: end.damage,
    });
    Ok(())
}

/// A `/log` message, if it is `foxglove.Log` JSON.
fn log_line(data: &[u8], log_ns: u64) -> Option<LogLine> {
    let v: serde_json::Value = serde_json::from_slice(data).ok()?;
    Some(LogLine {
        log_ns,
        level: LogLevel::from_code(v["level"].as_u64().unwrap_or(0)),
        name: v["name"].as_str().unwrap_or("").to_string(),
        message: v["message"].as_str().unwrap_or("").to_string(),
    })
}
