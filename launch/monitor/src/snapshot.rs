//! The monitor's model: one [`Snapshot`] of a running stack (what the
//! screen shows and what `stillwater top --once --json` prints), and the
//! pure functions it is computed with: a process's state from its pid and
//! heartbeat, windowed rates and counts from the cumulative counters of
//! `diag/stats`, radians to degrees, the tracking error.
//!
//! Nothing here touches IPC, files or clocks: every input is a value.
//! Numbers that are not finite become `None` (JSON `null`, "—" on screen).

use serde::Serialize;

/// A process whose heartbeat has not advanced for longer than this is stale.
pub const STALE_AFTER_NS: u64 = 500_000_000;
/// A point of a counter history this much later than a window's start still
/// counts as its start (half a stats period: a 1 s window over 10 Hz
/// samples starts at the sample ~1 s back, not ~1.1 s).
pub const WINDOW_TOLERANCE_NS: u64 = 50_000_000;

/// Where a process of the stack is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ProcState {
    /// Its pid is alive and its `diag/stats` heartbeat advances (or it
    /// publishes none: the recorder).
    Running,
    /// Its pid is alive but no heartbeat advanced for [`STALE_AFTER_NS`]
    /// (hung, stopped, or not yet publishing).
    Stale,
    /// Its pid is not alive: the supervisor restarts it, or the run ends.
    Dead,
    /// Not started yet: not in the supervisor's list (sim-hardware starts
    /// last).
    Pending,
}

impl ProcState {
    /// Its name on screen and in JSON.
    pub fn name(self) -> &'static str {
        match self {
            ProcState::Running => "running",
            ProcState::Stale => "stale",
            ProcState::Dead => "dead",
            ProcState::Pending => "pending",
        }
    }
}

/// The state of a started process: `alive` (its pid, a child of the
/// supervisor, not a zombie), whether it publishes a heartbeat at all, and
/// how long ago its heartbeat last advanced (or, before the first one, how
/// long the monitor has been looking).
pub fn classify(alive: bool, has_heartbeat: bool, since_advance_ns: u64) -> ProcState {
    if !alive {
        ProcState::Dead
    } else if !has_heartbeat || since_advance_ns <= STALE_AFTER_NS {
        ProcState::Running
    } else {
        ProcState::Stale
    }
}

/// The cumulative counters of one `diag/stats` sample, at its stamp.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Counts {
    /// When it was published (CLOCK_MONOTONIC ns).
    pub t_ns: u64,
    /// Cycles since the process started.
    pub cycles: u64,
    /// Deadline misses since the process started.
    pub deadline_misses: u64,
    /// Input samples lost since the process started.
    pub lost: u64,
}

/// The index of the point a window of `window_ns` ending at the newest
/// point starts at: the newest point at least `window_ns` (less
/// [`WINDOW_TOLERANCE_NS`]) before the newest, else the oldest. `points`
/// are in time order; `None` with fewer than two.
pub fn window_start(points: &[Counts], window_ns: u64) -> Option<usize> {
    if points.len() < 2 {
        return None;
    }
    let newest = points[points.len() - 1].t_ns;
    let reach = window_ns.saturating_sub(WINDOW_TOLERANCE_NS);
    let start = points[..points.len() - 1]
        .iter()
        .rposition(|p| newest.saturating_sub(p.t_ns) >= reach)
        .unwrap_or(0);
    Some(start)
}

/// Cycles per second over the window of `window_ns` ending at the newest
/// point (`None`: fewer than two points, no time between them, or a
/// counter that went back).
pub fn rate_hz(points: &[Counts], window_ns: u64) -> Option<f64> {
    let i = window_start(points, window_ns)?;
    let (a, b) = (points[i], points[points.len() - 1]);
    let dt = b.t_ns.checked_sub(a.t_ns).filter(|d| *d > 0)?;
    let dc = b.cycles.checked_sub(a.cycles)?;
    Some(dc as f64 / (dt as f64 / 1e9))
}

/// How much the counter `f` grew over the window of `window_ns` ending at
/// the newest point (`None` as for [`rate_hz`]).
pub fn growth(points: &[Counts], window_ns: u64, f: impl Fn(&Counts) -> u64) -> Option<u64> {
    let i = window_start(points, window_ns)?;
    f(&points[points.len() - 1]).checked_sub(f(&points[i]))
}

/// The time the window of `window_ns` really spans (s), for the figures of
/// [`rate_hz`] and [`growth`].
pub fn window_span_s(points: &[Counts], window_ns: u64) -> Option<f64> {
    let i = window_start(points, window_ns)?;
    Some(points[points.len() - 1].t_ns.saturating_sub(points[i].t_ns) as f64 / 1e9)
}

/// `x` if it is finite.
pub fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

/// Radians to degrees; `None` if not finite.
pub fn deg(rad: f64) -> Option<f64> {
    finite(rad.to_degrees())
}

/// Every angle of `rad` in degrees.
pub fn degs<const N: usize>(rad: [f64; N]) -> [Option<f64>; N] {
    rad.map(deg)
}

/// Every value of `x` if finite.
pub fn finites<const N: usize>(x: [f64; N]) -> [Option<f64>; N] {
    x.map(finite)
}

/// The tracking error `theta_d - theta` per axis, in degrees.
pub fn error_deg(theta_d: [f64; 3], theta: [f64; 3]) -> [Option<f64>; 3] {
    [0, 1, 2].map(|i| deg(theta_d[i] - theta[i]))
}

/// A time of `diag/stats` in µs; `None` for 0 (no value in the interval,
/// or no interval completed yet).
pub fn us_nonzero(ns: u64) -> Option<f64> {
    (ns > 0).then(|| ns as f64 / 1e3)
}

/// Nanoseconds to seconds.
pub fn secs(ns: u64) -> f64 {
    ns as f64 / 1e9
}

/// One process of the stack.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ProcessRow {
    /// Its name in the topology table.
    pub name: String,
    /// Where it is.
    pub state: ProcState,
    /// Its pid (from `supervisor.json`).
    pub pid: Option<u32>,
    /// The publisher epoch of this start.
    pub epoch: Option<u32>,
    /// How often the supervisor restarted it (`None`: the supervisor does
    /// not say).
    pub restarts: Option<u32>,
    /// Its newest heartbeat (`None`: none seen, or it publishes none).
    pub heartbeat: Option<u64>,
    /// Seconds since its heartbeat last advanced.
    pub stats_age_s: Option<f64>,
    /// Cycles since it started.
    pub cycles: Option<u64>,
    /// Cycles per second over the rate window (running processes only).
    pub cycle_rate_hz: Option<f64>,
    /// Median compute time over its last completed second (µs).
    pub compute_p50_us: Option<f64>,
    /// 99th percentile of the compute time over its last second (µs).
    pub compute_p99_us: Option<f64>,
    /// 99th percentile of its input age over its last second (µs).
    pub input_age_p99_us: Option<f64>,
    /// Deadline misses over the count window.
    pub deadline_misses: Option<u64>,
    /// Input samples lost over the count window.
    pub lost: Option<u64>,
}

/// The controller's status (`op/status`), in force now.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StatusView {
    /// The pointing state (`PointingState` name, or `code N`).
    pub mode: String,
    /// The frame of `target_deg`: "S" (world), "O" (catamaran), or `None`
    /// where the mode has no target (scenario, track-sine).
    pub target_frame: Option<&'static str>,
    /// The target now in force (deg, Z-Y-X Euler α, β, γ).
    pub target_deg: [Option<f64>; 3],
    /// The slew-rate limit now in force (deg/s).
    pub slew_deg_s: Option<f64>,
    /// A target change is still blending in.
    pub moving: bool,
    /// The reference of the last control cycle, relative to {O} (deg).
    pub reference_deg: [Option<f64>; 3],
    /// Commands accepted since the controller started.
    pub accepted_total: u64,
    /// Commands refused since the controller started.
    pub refused_total: u64,
    /// Seconds since this status arrived.
    pub age_s: f64,
}

/// The operator's last command, as the controller's answer echoes it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CommandView {
    /// The command's sequence number.
    pub seq: u64,
    /// The issuing process.
    pub issuer_pid: u32,
    /// The mode asked for (`OpMode` name, or `code N`).
    pub mode: String,
    /// The target asked for (deg).
    pub target_deg: [Option<f64>; 3],
    /// The slew asked for (deg/s; 0: the launch file's).
    pub slew_deg_s: Option<f64>,
    /// The answer: accepted.
    pub accepted: bool,
    /// Why it was refused (`Refusal` name, or `code N`).
    pub refusal: Option<String>,
    /// Seconds since the answer arrived.
    pub age_s: f64,
}

/// The platform now.
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct Platform {
    /// The controller's status (`None`: no `op/status` yet).
    pub status: Option<StatusView>,
    /// The operator's last command and its answer (`None`: none seen).
    pub last_command: Option<CommandView>,
    /// The estimated attitude relative to the catamaran (deg; `ctrl/torque`).
    pub attitude_deg: Option<[Option<f64>; 3]>,
    /// The reference of the same cycle (deg).
    pub reference_deg: Option<[Option<f64>; 3]>,
    /// `reference - attitude` (deg).
    pub error_deg: Option<[Option<f64>; 3]>,
    /// Seconds since that `ctrl/torque` sample arrived.
    pub torque_age_s: Option<f64>,
    /// The tensions the drives apply (N; `hw/state`).
    pub tensions_n: Option<[Option<f64>; 4]>,
    /// The drives' tension set-points (N).
    pub tension_setpoints_n: Option<[Option<f64>; 4]>,
    /// The drives are braked.
    pub braked: Option<bool>,
    /// The plant's scenario time (s).
    pub scenario_s: Option<f64>,
    /// Seconds since that `hw/state` sample arrived.
    pub plant_age_s: Option<f64>,
}

/// What the monitor's link to the stack is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Link {
    /// Subscribed to the stack's services.
    Connected,
    /// The supervisor is starting the stack (sim-hardware not started yet).
    Starting,
    /// sim-hardware (or every child) is not alive: restarting, or the run
    /// is ending; the monitor has let go of the stack's shared memory
    /// meanwhile.
    Down,
    /// The supervisor is gone: the run ended.
    Ended,
    /// The services could not be opened (the message says why).
    Failed,
}

impl Link {
    /// Its words on screen.
    pub fn describe(self) -> &'static str {
        match self {
            Link::Connected => "connected",
            Link::Starting => "stack starting",
            Link::Down => "stack down: restarting or ending",
            Link::Ended => "run ended",
            Link::Failed => "cannot subscribe",
        }
    }
}

/// One snapshot of a running stack.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Snapshot {
    /// The run directory.
    pub run_dir: String,
    /// The supervisor's pid.
    pub supervisor_pid: u32,
    /// The supervisor is alive.
    pub supervisor_alive: bool,
    /// The run's iceoryx2 prefix.
    pub prefix: String,
    /// The monitor's link to the stack.
    pub link: Link,
    /// Why the link failed, if it did.
    pub link_error: Option<String>,
    /// How long the monitor has observed the stack (s).
    pub window_s: f64,
    /// The window of `cycle_rate_hz` (s; at most `window_s`).
    pub rate_window_s: f64,
    /// The window of `deadline_misses` and `lost` (s; at most `window_s`).
    pub count_window_s: f64,
    /// Every process of the topology table, in data-path order.
    pub processes: Vec<ProcessRow>,
    /// The platform.
    pub platform: Platform,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pts(v: &[(u64, u64, u64, u64)]) -> Vec<Counts> {
        v.iter()
            .map(|&(t_ms, cycles, deadline_misses, lost)| Counts {
                t_ns: t_ms * 1_000_000,
                cycles,
                deadline_misses,
                lost,
            })
            .collect()
    }

    #[test]
    fn states_from_pid_and_heartbeat() {
        assert_eq!(classify(false, true, 0), ProcState::Dead);
        assert_eq!(classify(false, false, 0), ProcState::Dead);
        assert_eq!(classify(true, true, 100_000_000), ProcState::Running);
        assert_eq!(classify(true, true, STALE_AFTER_NS), ProcState::Running);
        assert_eq!(classify(true, true, STALE_AFTER_NS + 1), ProcState::Stale);
        // No heartbeat to judge (the recorder): alive is running.
        assert_eq!(classify(true, false, u64::MAX), ProcState::Running);
        assert_eq!(ProcState::Pending.name(), "pending");
        assert_eq!(
            serde_json::to_value(ProcState::Stale).unwrap(),
            serde_json::json!("stale")
        );
    }

    #[test]
    fn rates_and_counts_from_cumulative_counters() {
        // 10 Hz samples of a 1 kHz process, 12 s of them: one miss per
        // second from t = 5 s, 3 samples lost at t = 11.05 s.
        let v: Vec<(u64, u64, u64, u64)> = (0..=120)
            .map(|k| {
                let t = k * 100;
                let misses = if t >= 5_000 {
                    (t - 5_000) / 1_000 + 1
                } else {
                    0
                };
                let lost = if t > 11_050 { 3 } else { 0 };
                (t, t, misses, lost)
            })
            .collect();
        let p = pts(&v);
        let r = rate_hz(&p, 1_000_000_000).unwrap();
        assert!((r - 1000.0).abs() < 1e-9, "{r}");
        assert_eq!(window_span_s(&p, 1_000_000_000), Some(1.0));
        // Over the last 10 s (t = 2..12 s): misses at 5, 6, ..., 12 s.
        assert_eq!(growth(&p, 10_000_000_000, |c| c.deadline_misses), Some(8));
        assert_eq!(growth(&p, 10_000_000_000, |c| c.lost), Some(3));
        assert_eq!(window_span_s(&p, 10_000_000_000), Some(10.0));
        // Over the last second: the miss at 12 s only (11 s is the start).
        assert_eq!(growth(&p, 1_000_000_000, |c| c.deadline_misses), Some(1));
        // A window longer than the history: all of it.
        assert_eq!(window_span_s(&p, 60_000_000_000), Some(12.0));
        assert_eq!(growth(&p, 60_000_000_000, |c| c.deadline_misses), Some(8));
    }

    #[test]
    fn windows_with_jitter_short_histories_and_resets() {
        // Samples 95..105 ms apart: the 1 s window starts at the sample
        // nearest to 1 s back that is at least 0.95 s back.
        let p = pts(&[
            (0, 0, 0, 0),
            (98, 98, 0, 0),
            (203, 203, 0, 0),
            (1_002, 1_002, 0, 0),
            (1_099, 1_099, 0, 0),
            (1_197, 1_197, 0, 0),
        ]);
        assert_eq!(window_start(&p, 1_000_000_000), Some(2));
        let r = rate_hz(&p, 1_000_000_000).unwrap();
        assert!((r - 1000.0).abs() < 1e-9);
        // Fewer than two points: nothing to say.
        assert_eq!(rate_hz(&p[..1], 1_000_000_000), None);
        assert_eq!(growth(&[], 1_000_000_000, |c| c.lost), None);
        // A counter that went back (never within one pid): no figure.
        let back = pts(&[(0, 500, 4, 0), (1_000, 100, 1, 0)]);
        assert_eq!(rate_hz(&back, 1_000_000_000), None);
        assert_eq!(growth(&back, 1_000_000_000, |c| c.deadline_misses), None);
        // Two samples at the same instant: no rate.
        let same = pts(&[(10, 0, 0, 0), (10, 5, 0, 0)]);
        assert_eq!(rate_hz(&same, 1_000_000_000), None);
        // A process that stopped cycling but still publishes: 0 Hz.
        let idle = pts(&[(0, 7, 0, 0), (500, 7, 0, 0), (1_000, 7, 0, 0)]);
        assert_eq!(rate_hz(&idle, 1_000_000_000), Some(0.0));
    }

    #[test]
    fn degrees_error_and_garbage() {
        let d = deg(std::f64::consts::FRAC_PI_2).unwrap();
        assert!((d - 90.0).abs() < 1e-12);
        assert_eq!(deg(f64::NAN), None);
        assert_eq!(deg(f64::INFINITY), None);
        assert_eq!(deg(f64::MAX), None); // overflows to inf in degrees
        let e = error_deg([0.1, 0.0, f64::NAN], [0.05, 0.02, 0.0]);
        assert!((e[0].unwrap() - 0.05f64.to_degrees()).abs() < 1e-12);
        assert!((e[1].unwrap() + 0.02f64.to_degrees()).abs() < 1e-12);
        assert_eq!(e[2], None);
        assert_eq!(error_deg([f64::INFINITY; 3], [f64::INFINITY; 3]), [None; 3]);
        assert_eq!(finites([1.0, f64::NEG_INFINITY]), [Some(1.0), None]);
        assert_eq!(us_nonzero(0), None);
        assert_eq!(us_nonzero(1_500), Some(1.5));
        // Non-finite values serialise as null.
        let v = serde_json::to_value(degs([f64::NAN, 0.0])).unwrap();
        assert_eq!(v, serde_json::json!([null, 0.0]));
    }
}
