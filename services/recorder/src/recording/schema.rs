//! The channels of a recording and their schemas.
//!
//! Every service of the stack is one channel. Its messages are `cdr`
//! (the encoding of ROS 2, which Foxglove and Lichtblick decode from the
//! schema alone) and its schema a `ros2msg` definition laid out exactly
//! like the `#[repr(C)]` sample: CDR aligns every primitive to its own size
//! from the start of the payload, as `#[repr(C)]` does, and no sample holds
//! padding (`bytemuck::Pod` proves it), so a message is the 4-byte CDR
//! encapsulation header followed by the sample's bytes as they are in
//! shared memory. Writing a message costs one copy; no field is converted.
//!
//! Field names carry their SI unit (`theta_rad`, `gyro_p_rad_s`,
//! `tension_n`); frames are named as in `docs/model.md`: {P} the platform,
//! {O} the catamaran, {S} the world.

use shared_types::{
    EstState, HasHeader, HeadingSample, OpCommand, OpStatus, PlantSnapshot, RawHw, SenseSample,
    Stats, TorqueCmd, Truth, WinchCmd,
};

mod defs;
use defs::{
    CMD_DEF, EST_DEF, HEADING_DEF, OP_COMMAND_DEF, OP_STATUS_DEF, RAW_DEF, SENSE_DEF, STATE_DEF,
    STATS_DEF, TORQUE_DEF, TRUTH_DEF,
};

/// The schema encoding of every sample channel.
pub const SCHEMA_ENCODING: &str = "ros2msg";
/// The message encoding of every sample channel.
pub const MESSAGE_ENCODING: &str = "cdr";

/// The CDR encapsulation header of this host's byte order: `CDR_LE`
/// (0x0001) or `CDR_BE` (0x0000), options 0.
pub const CDR_HEADER: [u8; 4] = if cfg!(target_endian = "little") {
    [0x00, 0x01, 0x00, 0x00]
} else {
    [0x00, 0x00, 0x00, 0x00]
};

/// The type name of the common header (a dependency of every schema).
pub const HEADER_TYPE: &str = "stillwater_msgs/Header";

/// The common header's definition.
pub const HEADER_DEF: &str = "\
# The header of every stillwater sample.
uint64 seq        # the publisher's sequence number: +1 per sample, 0 again after a restart
uint64 cycle      # the 1 kHz hardware cycle it descends from (scenario time = cycle x 1 ms)
uint64 origin_ns  # when the raw reading it descends from was taken (CLOCK_MONOTONIC ns; simulated ns in stillwater sim)
uint64 stamp_ns   # when it was published (the same clock)
uint32 epoch      # the publisher's epoch: a new value after every (re)start
uint32 flags      # health flags (FLAG_* in shared-types/src/flags.rs), ORed along the chain
";

/// One channel of a recording: one service of the stack.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Channel {
    Raw,
    Heading,
    Truth,
    Sense,
    Est,
    Torque,
    Cmd,
    State,
    OpCommand,
    OpStatus,
    Stats,
    /// The standby chain's `b/est/state`, `b/ctrl/torque`, `b/hw/winch-cmd`
    /// (the same schemas as the primary's): a run with the standby on has
    /// both chains' samples, so that its trace follows the chain the
    /// drives applied.
    EstB,
    TorqueB,
    CmdB,
}

impl Channel {
    /// How many channels there are.
    pub const COUNT: usize = 14;

    /// Every channel, in the order of the data path (the standby chain's last).
    pub const ALL: [Channel; Channel::COUNT] = [
        Channel::Raw,
        Channel::Heading,
        Channel::Truth,
        Channel::Sense,
        Channel::Est,
        Channel::Torque,
        Channel::Cmd,
        Channel::State,
        Channel::OpCommand,
        Channel::OpStatus,
        Channel::Stats,
        Channel::EstB,
        Channel::TorqueB,
        Channel::CmdB,
    ];

    /// The standby chain's channel of the same service, if it has one.
    pub fn standby(self) -> Option<Channel> {
        match self {
            Channel::Est => Some(Channel::EstB),
            Channel::Torque => Some(Channel::TorqueB),
            Channel::Cmd => Some(Channel::CmdB),
            _ => None,
        }
    }

    /// The primary chain's channel of the same service (itself for all
    /// but the standby's).
    pub fn primary(self) -> Channel {
        match self {
            Channel::EstB => Channel::Est,
            Channel::TorqueB => Channel::Torque,
            Channel::CmdB => Channel::Cmd,
            c => c,
        }
    }

    /// The index of the channel in [`Self::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }

    /// The topic: the service name without the `stillwater/` prefix.
    pub fn topic(self) -> &'static str {
        match self {
            Channel::Raw => "/hw/raw",
            Channel::Heading => "/hw/heading",
            Channel::Truth => "/hw/truth",
            Channel::Sense => "/sense/sample",
            Channel::Est => "/est/state",
            Channel::Torque => "/ctrl/torque",
            Channel::Cmd => "/hw/winch-cmd",
            Channel::State => "/hw/state",
            Channel::OpCommand => "/op/command",
            Channel::OpStatus => "/op/status",
            Channel::Stats => "/diag/stats",
            Channel::EstB => "/b/est/state",
            Channel::TorqueB => "/b/ctrl/torque",
            Channel::CmdB => "/b/hw/winch-cmd",
        }
    }

    /// The channel of topic `t`.
    pub fn of_topic(t: &str) -> Option<Channel> {
        Channel::ALL.into_iter().find(|c| c.topic() == t)
    }

    /// The schema's name.
    pub fn schema_name(self) -> &'static str {
        match self {
            Channel::Raw => "stillwater_msgs/msg/RawHw",
            Channel::Heading => "stillwater_msgs/msg/HeadingSample",
            Channel::Truth => "stillwater_msgs/msg/Truth",
            Channel::Sense => "stillwater_msgs/msg/SenseSample",
            Channel::Est | Channel::EstB => "stillwater_msgs/msg/EstState",
            Channel::Torque | Channel::TorqueB => "stillwater_msgs/msg/TorqueCmd",
            Channel::Cmd | Channel::CmdB => "stillwater_msgs/msg/WinchCmd",
            Channel::State => "stillwater_msgs/msg/PlantSnapshot",
            Channel::OpCommand => "stillwater_msgs/msg/OpCommand",
            Channel::OpStatus => "stillwater_msgs/msg/OpStatus",
            Channel::Stats => "stillwater_msgs/msg/Stats",
        }
    }

    /// The size of the sample (the message is 4 bytes more).
    pub fn sample_size(self) -> usize {
        use core::mem::size_of;
        match self {
            Channel::Raw => size_of::<RawHw>(),
            Channel::Heading => size_of::<HeadingSample>(),
            Channel::Truth => size_of::<Truth>(),
            Channel::Sense => size_of::<SenseSample>(),
            Channel::Est | Channel::EstB => size_of::<EstState>(),
            Channel::Torque | Channel::TorqueB => size_of::<TorqueCmd>(),
            Channel::Cmd | Channel::CmdB => size_of::<WinchCmd>(),
            Channel::State => size_of::<PlantSnapshot>(),
            Channel::OpCommand => size_of::<OpCommand>(),
            Channel::OpStatus => size_of::<OpStatus>(),
            Channel::Stats => size_of::<Stats>(),
        }
    }

    /// The sample's own fields (after `stillwater_msgs/Header header`).
    pub fn definition(self) -> &'static str {
        match self {
            Channel::Raw => RAW_DEF,
            Channel::Heading => HEADING_DEF,
            Channel::Truth => TRUTH_DEF,
            Channel::Sense => SENSE_DEF,
            Channel::Est | Channel::EstB => EST_DEF,
            Channel::Torque | Channel::TorqueB => TORQUE_DEF,
            Channel::Cmd | Channel::CmdB => CMD_DEF,
            Channel::State => STATE_DEF,
            Channel::OpCommand => OP_COMMAND_DEF,
            Channel::OpStatus => OP_STATUS_DEF,
            Channel::Stats => STATS_DEF,
        }
    }

    /// The whole `ros2msg` schema: the definition, then the header's as a
    /// dependency (the layout of a ROS 2 bag's schemas).
    pub fn schema_text(self) -> String {
        format!(
            "stillwater_msgs/Header header\n{}{}\nMSG: {HEADER_TYPE}\n{HEADER_DEF}",
            self.definition(),
            "=".repeat(80)
        )
    }
}

/// A sample that is recorded: its bytes are its CDR payload.
pub trait Recorded: bytemuck::Pod + HasHeader {
    /// Its channel.
    const CHANNEL: Channel;
}

macro_rules! recorded {
    ($($t:ty => $c:ident),* $(,)?) => {$(
        impl Recorded for $t {
            const CHANNEL: Channel = Channel::$c;
        }
    )*};
}
recorded!(
    RawHw => Raw,
    HeadingSample => Heading,
    Truth => Truth,
    SenseSample => Sense,
    EstState => Est,
    TorqueCmd => Torque,
    WinchCmd => Cmd,
    PlantSnapshot => State,
    OpCommand => OpCommand,
    OpStatus => OpStatus,
    Stats => Stats,
);

/// Why a message does not decode as its channel's sample.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    #[error("{len} bytes, where a {topic} message has {want}")]
    Length {
        topic: &'static str,
        len: usize,
        want: usize,
    },
    #[error("CDR encapsulation header {got:02x?}, where this host writes {want:02x?}")]
    Encapsulation { got: [u8; 4], want: [u8; 4] },
}

/// The message of `sample`, into `out` (cleared first).
pub fn encode<T: Recorded>(sample: &T, out: &mut Vec<u8>) {
    out.clear();
    out.extend_from_slice(&CDR_HEADER);
    out.extend_from_slice(bytemuck::bytes_of(sample));
}

/// The sample of message `data`.
pub fn decode<T: Recorded>(data: &[u8]) -> Result<T, DecodeError> {
    let want = 4 + core::mem::size_of::<T>();
    if data.len() != want {
        return Err(DecodeError::Length {
            topic: T::CHANNEL.topic(),
            len: data.len(),
            want,
        });
    }
    let got = [data[0], data[1], data[2], data[3]];
    if got != CDR_HEADER {
        return Err(DecodeError::Encapsulation {
            got,
            want: CDR_HEADER,
        });
    }
    Ok(bytemuck::pod_read_unaligned(&data[4..]))
}

/// A primitive of a schema.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Prim {
    F64,
    U64,
    U32,
}

impl Prim {
    fn size(self) -> usize {
        match self {
            Prim::F64 | Prim::U64 => 8,
            Prim::U32 => 4,
        }
    }
}

/// One field of a sample as its schema lays it out.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Field {
    /// `header.cycle`, `theta_rad`, ...
    pub name: String,
    /// Byte offset in the sample.
    pub offset: usize,
    pub prim: Prim,
    /// Elements (1: not an array).
    pub count: usize,
}

fn parse_fields(def: &str, prefix: &str, base: usize, out: &mut Vec<Field>) -> usize {
    let mut off = base;
    for line in def.lines() {
        let line = line.split('#').next().unwrap_or("").trim();
        let mut it = line.split_whitespace();
        let (Some(ty), Some(name)) = (it.next(), it.next()) else {
            continue;
        };
        let (base_ty, count) = match ty.split_once('[') {
            Some((b, n)) => (b, n.trim_end_matches(']').parse::<usize>().unwrap_or(1)),
            None => (ty, 1),
        };
        let prim = match base_ty {
            "float64" => Prim::F64,
            "uint64" => Prim::U64,
            "uint32" => Prim::U32,
            HEADER_TYPE => {
                off = parse_fields(HEADER_DEF, &format!("{prefix}{name}."), off, out);
                continue;
            }
            _ => continue,
        };
        off = off.next_multiple_of(prim.size());
        out.push(Field {
            name: format!("{prefix}{name}"),
            offset: off,
            prim,
            count,
        });
        off += prim.size() * count;
    }
    off
}

/// The fields of `c`'s sample, in order, with their offsets: the schema
/// read as a layout (what a reader of the schema decodes).
pub fn fields(c: Channel) -> Vec<Field> {
    let mut v = Vec::new();
    parse_fields(
        &format!("{HEADER_TYPE} header\n{}", c.definition()),
        "",
        0,
        &mut v,
    );
    v
}

/// One element of `f` in `bytes` (a sample's), as text.
fn element(f: &Field, bytes: &[u8], i: usize) -> (u64, String) {
    let at = f.offset + i * f.prim.size();
    let b = |n: usize| -> [u8; 8] {
        let mut a = [0u8; 8];
        a[..n].copy_from_slice(&bytes[at..at + n]);
        a
    };
    match f.prim {
        Prim::F64 => {
            let x = f64::from_ne_bytes(b(8));
            (x.to_bits(), format!("{x:e}"))
        }
        Prim::U64 => {
            let x = u64::from_ne_bytes(b(8));
            (x, x.to_string())
        }
        Prim::U32 => {
            let x = u32::from_ne_bytes(b(4)[..4].try_into().unwrap_or([0; 4]));
            (u64::from(x), x.to_string())
        }
    }
}

/// A field that differs between two samples of one channel.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct FieldDiff {
    /// `theta_rad[1]`, `header.flags`.
    pub field: String,
    pub a: String,
    pub b: String,
}

/// The first field (in layout order) whose bits differ between samples
/// `a` and `b` of `fields`' channel, leaving out the fields named in
/// `skip`; and how many elements differ in all.
pub fn differences(
    fields: &[Field],
    a: &[u8],
    b: &[u8],
    skip: &[&str],
) -> (Option<FieldDiff>, usize) {
    let mut first = None;
    let mut n = 0;
    for f in fields.iter().filter(|f| !skip.contains(&f.name.as_str())) {
        for i in 0..f.count {
            if f.offset + (i + 1) * f.prim.size() > a.len().min(b.len()) {
                break;
            }
            let (x, xs) = element(f, a, i);
            let (y, ys) = element(f, b, i);
            if x != y {
                n += 1;
                first.get_or_insert_with(|| FieldDiff {
                    field: if f.count > 1 {
                        format!("{}[{i}]", f.name)
                    } else {
                        f.name.clone()
                    },
                    a: xs,
                    b: ys,
                });
            }
        }
    }
    (first, n)
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_types::Header;

    /// The CDR size of a `ros2msg` definition (primitives and fixed arrays
    /// of them, and the header), aligned as CDR aligns.
    fn cdr_size(def: &str) -> usize {
        let mut off = 0usize;
        for line in def.lines() {
            let line = line.split('#').next().unwrap().trim();
            if line.is_empty() {
                continue;
            }
            let ty = line.split_whitespace().next().unwrap();
            let (base, n) = match ty.split_once('[') {
                Some((b, rest)) => (b, rest.trim_end_matches(']').parse::<usize>().unwrap()),
                None => (ty, 1),
            };
            let size = match base {
                "float64" | "uint64" => 8,
                "uint32" => 4,
                HEADER_TYPE => {
                    off = off.next_multiple_of(8) + cdr_size(HEADER_DEF);
                    continue;
                }
                other => panic!("type {other} not in the test's table"),
            };
            off = off.next_multiple_of(size) + size * n;
        }
        off
    }

    #[test]
    fn fields_are_where_the_struct_has_them() {
        let f = fields(Channel::Est);
        let at = |n: &str| f.iter().find(|x| x.name == n).unwrap().offset;
        assert_eq!(at("header.cycle"), core::mem::offset_of!(Header, cycle));
        assert_eq!(at("theta_rad"), core::mem::offset_of!(EstState, theta));
        assert_eq!(
            at("heading_aided"),
            core::mem::offset_of!(EstState, heading_aided)
        );
        let mut a = EstState::default();
        let mut b = a;
        b.theta[2] = 1.0;
        b.header.stamp_ns = 5;
        let (d, n) = differences(
            &f,
            bytemuck::bytes_of(&a),
            bytemuck::bytes_of(&b),
            &["header.stamp_ns"],
        );
        assert_eq!(n, 1);
        assert_eq!(d.unwrap().field, "theta_rad[2]");
        a.theta[2] = 1.0;
        assert_eq!(
            differences(
                &f,
                bytemuck::bytes_of(&a),
                bytemuck::bytes_of(&b),
                &["header.stamp_ns"]
            )
            .1,
            0
        );
    }

    #[test]
    fn every_schema_lays_out_its_sample() {
        for c in Channel::ALL {
            let text = c.schema_text();
            let main = text.split("\n====").next().unwrap();
            assert_eq!(cdr_size(main), c.sample_size(), "{}", c.topic());
            assert_eq!(Channel::of_topic(c.topic()), Some(c));
            assert_eq!(Channel::ALL[c.index()], c);
        }
    }

    #[test]
    fn a_sample_round_trips_and_a_wrong_length_is_refused() {
        let mut e = EstState::default();
        e.theta = [0.1, -0.2, 0.3];
        e.header.cycle = 42;
        let mut buf = Vec::new();
        encode(&e, &mut buf);
        assert_eq!(buf.len(), 4 + core::mem::size_of::<EstState>());
        assert_eq!(decode::<EstState>(&buf), Ok(e));
        assert!(matches!(
            decode::<EstState>(&buf[..buf.len() - 1]),
            Err(DecodeError::Length { .. })
        ));
        buf[1] ^= 1;
        assert!(matches!(
            decode::<EstState>(&buf),
            Err(DecodeError::Encapsulation { .. })
        ));
    }
}
