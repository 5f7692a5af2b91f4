//! Sensor faults of the simulated hardware: a sensor that stops, sticks or
//! jumps at a scenario time, as real ones do (a cable to an IMU that breaks,
//! an ADC that freezes, a knock or a temperature step that shifts a bias).
//!
//! Launch file `[[sim.sensor_faults]]`, or `stillwater run|sim --fault`:
//!
//! | kind | what the sensor does from `at_s` (for `for_s`, else to the end) |
//! |---|---|
//! | `stop`  | delivers no new reading: the hardware holds the last one it delivered and marks the channel stale (`RawHw::stale`); the heading source sends nothing |
//! | `stick` | delivers the reading of `at_s` again and again, as new |
//! | `jump`  | delivers its reading plus `by`: °/s for a gyro, m/s² for an accelerometer, m for an encoder, ° for the heading |
//!
//! Times are scenario time (the cycle × 1 ms, as in the trace), in the
//! lockstep simulator and the real-time stack alike: the same fault hits
//! the same cycle. The sensors' noise is drawn as without the fault, so a
//! run with a fault differs from the run without it by the fault alone.

use serde::{Deserialize, Serialize};
use shared_types::{
    HeadingSample, RawHw, CH_ACCEL_O, CH_ACCEL_P, CH_ENCODER_0, CH_GYRO_O, CH_GYRO_P, PERIOD_NS,
};

use platform::params::ParamError;

/// The sensors a fault can hit, by their launch-file names: the channels
/// and the heading source (the first nine of
/// `shared_types::SENSOR_FAULT_NAMES`, by bit index).
pub const SENSOR_NAMES: &[&str] = shared_types::SENSOR_FAULT_NAMES.split_at(9).0;

/// One `[[sim.sensor_faults]]` entry (also what a sensor `--fault` is
/// parsed into).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorFaultEntry {
    /// Scenario time of the onset (s).
    pub at_s: f64,
    /// Which sensor ([`SENSOR_NAMES`]).
    pub sensor: String,
    /// "stop", "stick" or "jump".
    pub kind: String,
    /// How long it lasts (s, scenario time); to the end of the run without.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub for_s: Option<f64>,
    /// The jump (°/s, m/s², m or °: the sensor's unit, angles in degrees);
    /// only for "jump".
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub by: Option<f64>,
}

/// What a faulty sensor does.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SensorFaultKind {
    /// No new reading.
    Stop,
    /// The onset's reading, again and again.
    Stick,
    /// The reading plus this (SI: rad/s, m/s², m, rad).
    Jump(f64),
}

/// A checked sensor fault.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorFault {
    /// Index into [`SENSOR_NAMES`].
    pub sensor: usize,
    pub kind: SensorFaultKind,
    /// First faulty cycle.
    pub from_cycle: u64,
    /// First cycle after it (`u64::MAX`: to the end).
    pub until_cycle: u64,
}

impl SensorFaultEntry {
    /// The fault this entry describes, or what is wrong with it under
    /// `key` (e.g. `sim.sensor_faults[0]`).
    pub fn check(&self, key: &str) -> Result<SensorFault, ParamError> {
        let err = |field: &str, msg: String| ParamError::new(format!("{key}.{field}"), msg);
        if !(self.at_s.is_finite() && (0.0..1e7).contains(&self.at_s)) {
            return Err(err(
                "at_s",
                format!("must be a time >= 0 s, got {}", self.at_s),
            ));
        }
        let sensor = SENSOR_NAMES
            .iter()
            .position(|n| *n == self.sensor)
            .ok_or_else(|| {
                err(
                    "sensor",
                    format!(
                        "unknown sensor {:?}: one of {}",
                        self.sensor,
                        SENSOR_NAMES.join(", ")
                    ),
                )
            })?;
        let kind = match (self.kind.as_str(), self.by) {
            ("stop", None) => SensorFaultKind::Stop,
            ("stick", None) => SensorFaultKind::Stick,
            ("stop" | "stick", Some(_)) => {
                return Err(err("by", format!("only for \"jump\", not {:?}", self.kind)))
            }
            ("jump", Some(by)) if by.is_finite() && by != 0.0 && by.abs() <= 1e4 => {
                // the gyros and the heading in degrees at this edge
                let si = match sensor {
                    0 | 2 | 8 => by.to_radians(),
                    _ => by,
                };
                SensorFaultKind::Jump(si)
            }
            ("jump", Some(by)) => {
                return Err(err(
                    "by",
                    format!("must be a non-zero number within ±1e4, got {by}"),
                ))
            }
            ("jump", None) => {
                return Err(err(
                    "by",
                    "missing: how far the reading jumps (°/s, m/s², m or °)".into(),
                ))
            }
            (k, _) => {
                return Err(err(
                    "kind",
                    format!("unknown kind {k:?}: one of \"stop\", \"stick\", \"jump\""),
                ))
            }
        };
        let cycles = |s: f64| (s * 1e9 / PERIOD_NS as f64).round() as u64;
        let from_cycle = cycles(self.at_s);
        let until_cycle = match self.for_s {
            None => u64::MAX,
            Some(d) if d.is_finite() && d > 0.0 && d <= 1e7 => {
                from_cycle.saturating_add(cycles(d).max(1))
            }
            Some(d) => return Err(err("for_s", format!("must be > 0 s, got {d}"))),
        };
        Ok(SensorFault {
            sensor,
            kind,
            from_cycle,
            until_cycle,
        })
    }

    /// The entry as one writes it on the command line.
    pub fn text(&self) -> String {
        let mut t = format!("{} {} @{}s", self.kind, self.sensor, self.at_s);
        if let Some(by) = self.by {
            t += &format!(" by {by}");
        }
        if let Some(d) = self.for_s {
            t += &format!(" for {d}s");
        }
        t
    }
}

/// The values of a sensor (an IMU's three axes; an encoder's one first).
type Values = [f64; 3];

/// The faults of a run and what the faulty sensors hold.
#[derive(Debug, Clone, Default)]
pub struct SensorFaults {
    faults: Vec<(SensorFault, Option<Values>)>,
    /// The readings last delivered (what a stopped sensor holds).
    last: Option<RawHw>,
    /// The heading last delivered.
    last_heading: Option<f64>,
}

fn values(raw: &RawHw, sensor: usize) -> Values {
    match sensor {
        0 => raw.gyro_p,
        1 => raw.accel_p,
        2 => raw.gyro_o,
        3 => raw.accel_o,
        4..=7 => [raw.cable_len[sensor - 4], 0.0, 0.0],
        _ => [0.0; 3],
    }
}

fn set(raw: &mut RawHw, sensor: usize, v: &Values) {
    match sensor {
        0 => raw.gyro_p = *v,
        1 => raw.accel_p = *v,
        2 => raw.gyro_o = *v,
        3 => raw.accel_o = *v,
        4..=7 => raw.cable_len[sensor - 4] = v[0],
        _ => {}
    }
}

/// The `CH_*` bit of a sensor (0 for the heading, which is no channel).
fn channel(sensor: usize) -> u32 {
    match sensor {
        0 => CH_GYRO_P,
        1 => CH_ACCEL_P,
        2 => CH_GYRO_O,
        3 => CH_ACCEL_O,
        4..=7 => CH_ENCODER_0 << (sensor - 4),
        _ => 0,
    }
}

impl SensorFaults {
    /// The checked faults `faults`.
    pub fn new(faults: &[SensorFault]) -> Self {
        SensorFaults {
            faults: faults.iter().map(|f| (*f, None)).collect(),
            last: None,
            last_heading: None,
        }
    }

    /// Apply the faults active at `cycle` to the readings `raw` (the
    /// sensors' true readings of that cycle). Allocates nothing.
    pub fn apply(&mut self, cycle: u64, raw: &mut RawHw) {
        let live = *raw;
        for (f, held) in self.faults.iter_mut() {
            if f.sensor >= 8 {
                continue;
            }
            if !(f.from_cycle..f.until_cycle).contains(&cycle) {
                *held = None;
                continue;
            }
            let v = values(raw, f.sensor);
            match f.kind {
                SensorFaultKind::Stop => {
                    let last = self.last.as_ref().unwrap_or(&live);
                    let h = *held.get_or_insert_with(|| values(last, f.sensor));
                    set(raw, f.sensor, &h);
                    raw.stale |= channel(f.sensor);
                }
                SensorFaultKind::Stick => {
                    let h = *held.get_or_insert(v);
                    set(raw, f.sensor, &h);
                }
                SensorFaultKind::Jump(by) => {
                    let n = if f.sensor < 4 { 3 } else { 1 };
                    let mut j = v;
                    for x in j.iter_mut().take(n) {
                        *x += by;
                    }
                    set(raw, f.sensor, &j);
                }
            }
        }
        self.last = Some(*raw);
    }

    /// The heading sample `h` due at `cycle` as the faulty source delivers
    /// it (None: it delivers none).
    pub fn heading(&mut self, cycle: u64, h: Option<HeadingSample>) -> Option<HeadingSample> {
        let mut h = h?;
        for (f, held) in self.faults.iter_mut() {
            if f.sensor != 8 {
                continue;
            }
            if !(f.from_cycle..f.until_cycle).contains(&cycle) {
                *held = None;
                continue;
            }
            match f.kind {
                SensorFaultKind::Stop => return None,
                SensorFaultKind::Stick => {
                    let v =
                        held.get_or_insert([self.last_heading.unwrap_or(h.heading_rad), 0.0, 0.0]);
                    h.heading_rad = v[0];
                }
                SensorFaultKind::Jump(by) => {
                    h.heading_rad = platform::rotation::wrap_pi(h.heading_rad + by);
                }
            }
        }
        self.last_heading = Some(h.heading_rad);
        Some(h)
    }

    /// Is any fault planned?
    pub fn is_empty(&self) -> bool {
        self.faults.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn entry(kind: &str, sensor: &str, by: Option<f64>, for_s: Option<f64>) -> SensorFaultEntry {
        SensorFaultEntry {
            at_s: 0.005,
            sensor: sensor.into(),
            kind: kind.into(),
            for_s,
            by,
        }
    }

    fn raw(k: u64) -> RawHw {
        let x = k as f64;
        RawHw {
            gyro_p: [x, x + 0.5, x + 0.25],
            accel_o: [x, 0.0, 9.8],
            cable_len: [0.4 + x * 1e-3; 4],
            ..RawHw::default()
        }
    }

    #[test]
    fn entries_are_checked_with_their_key() {
        let f = entry("jump", "gyro_o", Some(2.0), Some(0.01))
            .check("k")
            .unwrap();
        assert_eq!((f.sensor, f.from_cycle, f.until_cycle), (2, 5, 15));
        assert_eq!(f.kind, SensorFaultKind::Jump(2f64.to_radians()));
        let f = entry("jump", "accel_p", Some(0.5), None)
            .check("k")
            .unwrap();
        assert_eq!(
            (f.kind, f.until_cycle),
            (SensorFaultKind::Jump(0.5), u64::MAX)
        );
        let f = entry("jump", "encoder_2", Some(0.002), None)
            .check("k")
            .unwrap();
        assert_eq!(f.kind, SensorFaultKind::Jump(0.002));
        for (e, key) in [
            (entry("stop", "compass", None, None), "k.sensor"),
            (entry("melt", "gyro_p", None, None), "k.kind"),
            (entry("stop", "gyro_p", Some(1.0), None), "k.by"),
            (entry("jump", "gyro_p", None, None), "k.by"),
            (entry("jump", "gyro_p", Some(0.0), None), "k.by"),
            (entry("jump", "gyro_p", Some(f64::NAN), None), "k.by"),
            (entry("stick", "gyro_p", None, Some(-1.0)), "k.for_s"),
        ] {
            assert_eq!(e.check("k").unwrap_err().key, key, "{e:?}");
        }
        let mut e = entry("stop", "gyro_p", None, None);
        e.at_s = -1.0;
        assert_eq!(e.check("k").unwrap_err().key, "k.at_s");
        assert_eq!(
            entry("jump", "gyro_o", Some(2.0), Some(1.5)).text(),
            "jump gyro_o @0.005s by 2 for 1.5s"
        );
    }

    #[test]
    fn stop_holds_the_last_reading_and_marks_it_stale() {
        let f = entry("stop", "gyro_p", None, Some(0.003))
            .check("k")
            .unwrap();
        let mut s = SensorFaults::new(&[f]);
        for k in 0..12 {
            let mut r = raw(k);
            s.apply(k, &mut r);
            if (5..8).contains(&k) {
                assert_eq!(r.gyro_p, raw(4).gyro_p, "cycle {k}");
                assert_eq!(r.stale, CH_GYRO_P);
            } else {
                assert_eq!(r, raw(k), "cycle {k}");
            }
            assert_eq!(r.accel_o, raw(k).accel_o);
        }
    }

    #[test]
    fn stick_repeats_the_onset_and_jump_offsets() {
        let st = entry("stick", "encoder_1", None, None).check("k").unwrap();
        let j = entry("jump", "accel_o", Some(0.5), None)
            .check("k")
            .unwrap();
        let mut s = SensorFaults::new(&[st, j]);
        for k in 0..10 {
            let mut r = raw(k);
            s.apply(k, &mut r);
            assert_eq!(r.stale, 0);
            if k >= 5 {
                assert_eq!(r.cable_len[1], raw(5).cable_len[1], "cycle {k}");
                assert_eq!(r.accel_o, [k as f64 + 0.5, 0.5, 10.3]);
            } else {
                assert_eq!(r, raw(k));
            }
            assert_eq!(r.cable_len[0], raw(k).cable_len[0]);
        }
    }

    #[test]
    fn the_heading_source_stops_sticks_and_jumps() {
        let h = |rad: f64| HeadingSample {
            heading_rad: rad,
            ..HeadingSample::default()
        };
        let stop = entry("stop", "heading", None, Some(0.002))
            .check("k")
            .unwrap();
        let mut s = SensorFaults::new(&[stop]);
        assert!(s.heading(4, Some(h(0.1))).is_some());
        assert!(s.heading(5, Some(h(0.2))).is_none());
        assert!(s.heading(7, Some(h(0.3))).is_some());
        let stick = entry("stick", "heading", None, None).check("k").unwrap();
        let mut s = SensorFaults::new(&[stick]);
        assert_eq!(s.heading(4, Some(h(0.1))).unwrap().heading_rad, 0.1);
        assert_eq!(s.heading(5, Some(h(0.2))).unwrap().heading_rad, 0.1);
        assert_eq!(s.heading(9, Some(h(0.3))).unwrap().heading_rad, 0.1);
        let jump = entry("jump", "heading", Some(90.0), None)
            .check("k")
            .unwrap();
        let mut s = SensorFaults::new(&[jump]);
        let out = s.heading(5, Some(h(3.0))).unwrap().heading_rad;
        assert!((out - (3.0 + std::f64::consts::FRAC_PI_2 - std::f64::consts::TAU)).abs() < 1e-12);
        assert!(s.heading(5, None).is_none());
    }
}
