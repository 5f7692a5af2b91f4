//! What every process main shares: the command line of the process
//! contract (`docs/process-contract.md`), the launch file, the run-directory
//! files and exit codes. [`process_main`] starts a process of the topology
//! table by its name; [`crate::stage::run_stage`] is then the whole life of
//! a downstream stage around its pure `step`, [`crate::tick::run_hardware`]
//! the whole life of the hardware process around its [`Hardware`]
//! implementation.
//!
//! [`Hardware`]: shared_types::hardware::Hardware
//!
//! A downstream stage's main is then a few lines:
//!
//! ```ignore
//! fn main() -> std::process::ExitCode {
//!     runtime::process::process_main(topology::SENSOR, |proc| {
//!         #[derive(serde::Deserialize)]
//!         struct Cfg { sensor: SensorConfig, sensors: SensorSpecs }
//!         let cfg: Cfg = proc.config()?;
//!         let mut stage = SensorStage::new(&cfg.sensor, &cfg.sensors, proc.epoch())
//!             .map_err(bad_config)?;
//!         run_stage(proc, &mut stage,
//!                   |s, raw, now| s.step(raw, now),
//!                   |s| serde_json::json!({ "rejected_channels": s.rejected_channels().total() }))
//!     })
//! }
//! ```
//!
//! Files a process writes into `--run-dir` (each written whole to a
//! temporary name and renamed, so a reader never sees half a file):
//! - `NAME.rt.json`: the [`RtReport`] of the real-time settings in effect;
//! - `NAME.ready`: its pid, once every port exists;
//! - at the end: `NAME.<hist>.hgrm` per histogram, `NAME.hist.json`, and
//!   `NAME.counters.json`.
//!
//! Exit codes: [`EXIT_OK`], [`EXIT_FAILURE`], [`EXIT_USAGE`] (bad
//! arguments or a launch file that makes no sense: nothing was run),
//! [`EXIT_NOT_CONNECTED`] (the hardware: the chain did not connect in time).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::Parser;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use shared_types::topology::{self, ProcessSettings, ProcessSpec, ProcessesConfig, Role};
use shared_types::Reject;

use crate::ipc::{IpcNode, PREFIX_ENV};
use crate::rt::RtReport;
use crate::timing::StageTimers;

/// Success.
pub const EXIT_OK: u8 = 0;
/// A failure while running (IPC, files).
pub const EXIT_FAILURE: u8 = 1;
/// Bad arguments or a launch file that makes no sense; nothing was run.
pub const EXIT_USAGE: u8 = 2;
/// sim-hardware: the chain did not connect within its bound.
pub const EXIT_NOT_CONNECTED: u8 = 3;

/// At most one warning line per this interval for a repeated condition.
pub const WARN_INTERVAL_NS: u64 = 1_000_000_000;

/// The command line of every stillwater process (see the process contract).
#[derive(Debug, Clone, Parser)]
#[command(
    about = "A process of the stillwater stack; normally started by `stillwater run`.",
    long_about = "A process of the stillwater stack, normally started by `stillwater run` \
(see docs/process-contract.md).\n\n\
It reads the sections it needs from the effective launch file, applies its \
[processes.NAME] real-time settings (writing RUN_DIR/NAME.rt.json), creates its \
iceoryx2 ports under PREFIX, writes RUN_DIR/NAME.ready (its pid) and runs until \
SIGTERM/SIGINT (sim-hardware: until run.duration_s has elapsed), then writes \
RUN_DIR/NAME.<hist>.hgrm, NAME.hist.json and NAME.counters.json and exits 0.\n\n\
Exit codes: 0 ok, 1 failure, 2 bad arguments or launch file, 3 chain not connected \
(sim-hardware). Log level: STILLWATER_LOG (e.g. debug)."
)]
pub struct ProcessArgs {
    /// The effective launch file written by the supervisor (TOML, all keys present).
    #[arg(long, value_name = "RUN_DIR/launch.toml")]
    pub launch: PathBuf,
    /// The run directory: ready, RT report, histograms and counters go here.
    #[arg(long, value_name = "RUN_DIR")]
    pub run_dir: PathBuf,
    /// The iceoryx2 prefix of this run (every run and test has its own).
    #[arg(long, env = PREFIX_ENV, value_name = "PREFIX")]
    pub prefix: String,
    /// The publisher epoch of this start (a new one at every restart; 0 or
    /// absent: a fresh one is drawn).
    #[arg(long, value_name = "N")]
    pub epoch: Option<u32>,
    /// A restart's state, written by the supervisor (JSON). sim-hardware:
    /// resume the plant from this snapshot and continue the clock at the
    /// cycle after it, without waiting for the chain (the others are
    /// running). controller: the operator's mode and target in force.
    #[arg(long, value_name = "FILE")]
    pub resume: Option<PathBuf>,
    /// The process of the topology table this start is, when the binary
    /// serves more than one (the standby chain's `sensor-b` runs
    /// `stillwater-sensor --name sensor-b`); absent: the binary's own.
    #[arg(long, value_name = "NAME")]
    pub name: Option<String>,
}

/// An error that ends the process with a given exit code.
#[derive(Debug)]
pub struct ExitError {
    /// The exit code.
    pub code: u8,
    /// What went wrong.
    pub error: anyhow::Error,
}

impl std::fmt::Display for ExitError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:#}", self.error)
    }
}

impl std::error::Error for ExitError {}

impl ExitError {
    /// An error with exit code `code`.
    pub fn new(code: u8, error: impl Into<anyhow::Error>) -> Self {
        ExitError {
            code,
            error: error.into(),
        }
    }
}

/// Wraps a configuration error (a stage's `new` refusing its parameters) so
/// that the process exits with [`EXIT_USAGE`].
pub fn bad_config<E>(e: E) -> anyhow::Error
where
    E: std::error::Error + Send + Sync + 'static,
{
    ExitError::new(
        EXIT_USAGE,
        anyhow::Error::new(e).context("invalid launch file"),
    )
    .into()
}

/// Names the process `sw-NAME` in `/proc/PID/comm` (what `top`, `ps` and
/// `perf` show; 15 bytes at most), where the binary's own name, cut to 15
/// bytes, would name a chain's twins alike (`stillwater-cont` for both
/// `controller` and `controller-b`).
fn set_comm(name: &str) {
    let mut comm: Vec<u8> = format!("sw-{name}").into_bytes();
    comm.truncate(15);
    let Ok(comm) = std::ffi::CString::new(comm) else {
        return;
    };
    if let Err(e) = nix::sys::prctl::set_name(&comm) {
        tracing::debug!("cannot set the process name: {e}");
    }
}

/// Runs a process main: parses the arguments (exit 2 on bad ones), starts
/// logging (`STILLWATER_LOG`, default `info`, on stderr), arms the death
/// signal on the supervisor's death ([`crate::parent::die_with_parent`]),
/// reads the launch file, then runs `body`. An error from `body` is logged
/// and mapped to its exit code ([`ExitError`], else [`EXIT_FAILURE`]).
pub fn process_main<F>(program: &'static str, body: F) -> ExitCode
where
    F: FnOnce(&Process) -> anyhow::Result<()>,
{
    let args = ProcessArgs::parse();
    init_logging();
    let name = args.name.clone().unwrap_or_else(|| program.to_string());
    set_comm(&name);
    let span = tracing::info_span!("proc", name).entered();
    let result = match topology::process(&name) {
        Some(spec) if spec.program == program => Process::new(spec, args).and_then(|p| body(&p)),
        Some(spec) => Err(ExitError::new(
            EXIT_USAGE,
            anyhow::anyhow!(
                "--name {name}: that process runs stillwater-{}, not stillwater-{program}",
                spec.program
            ),
        )
        .into()),
        None => Err(ExitError::new(
            EXIT_USAGE,
            anyhow::anyhow!(
                "`{name}` is not a process of the topology table (shared_types::topology)"
            ),
        )
        .into()),
    };
    let code = match result {
        Ok(()) => EXIT_OK,
        Err(e) => {
            let code = e
                .downcast_ref::<ExitError>()
                .map_or(EXIT_FAILURE, |x| x.code);
            // Once, on stderr (the supervisor keeps it), whatever the log level.
            eprintln!("stillwater-{name}: error: {e:#}");
            code
        }
    };
    drop(span);
    ExitCode::from(code)
}

/// Starts `tracing` output on stderr, filtered by `STILLWATER_LOG`
/// (default `info`). Idempotent.
pub fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_env("STILLWATER_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_target(false)
        .try_init();
}

/// One started process: its arguments, its launch-file text and its
/// `[processes.NAME]` settings.
#[derive(Debug)]
pub struct Process {
    spec: &'static ProcessSpec,
    args: ProcessArgs,
    launch_text: String,
    settings: ProcessSettings,
    epoch: u32,
    /// When it started (CLOCK_MONOTONIC ns): its counters' `wall_s`.
    started_ns: u64,
}

/// The CPU time this process used so far (user + system, s; 0 if the
/// kernel does not say).
pub fn own_cpu_s() -> f64 {
    use nix::sys::resource::{getrusage, UsageWho};
    getrusage(UsageWho::RUSAGE_SELF).map_or(0.0, |u| {
        let s = |t: nix::sys::time::TimeVal| t.tv_sec() as f64 + t.tv_usec() as f64 * 1e-6;
        s(u.user_time()) + s(u.system_time())
    })
}

#[derive(Deserialize)]
struct ProcessesOnly {
    #[serde(default)]
    processes: ProcessesConfig,
}

impl Process {
    /// Checks the arguments, arms the death signal, reads the launch file
    /// and its `[processes]` section, creates the run directory.
    pub fn new(spec: &'static ProcessSpec, args: ProcessArgs) -> anyhow::Result<Self> {
        // The hardware brakes its drives before it dies with the supervisor.
        let death = if spec.role == Role::Hardware {
            nix::sys::signal::Signal::SIGTERM
        } else {
            nix::sys::signal::Signal::SIGKILL
        };
        match crate::parent::die_with_parent_signal(death) {
            Ok(()) => {}
            Err(e @ crate::parent::ParentError::Orphaned { .. }) => {
                return Err(ExitError::new(EXIT_FAILURE, e).into())
            }
            Err(e) => tracing::warn!("{e}; this process will not die with its supervisor"),
        }
        let launch_text = std::fs::read_to_string(&args.launch).map_err(|e| {
            ExitError::new(
                EXIT_USAGE,
                anyhow::anyhow!("cannot read the launch file {}: {e}", args.launch.display()),
            )
        })?;
        let processes: ProcessesOnly = parse_toml(&launch_text, &args.launch)?;
        let settings = processes
            .processes
            .get(spec.name)
            .cloned()
            .unwrap_or_else(|| ProcessSettings::of(spec));
        if let Err(e) = settings.validate(spec.name, crate::rt::cpu_count()) {
            return Err(ExitError::new(EXIT_USAGE, e).into());
        }
        std::fs::create_dir_all(&args.run_dir).map_err(|e| {
            ExitError::new(
                EXIT_FAILURE,
                anyhow::anyhow!(
                    "cannot create the run directory {}: {e}",
                    args.run_dir.display()
                ),
            )
        })?;
        let epoch = match args.epoch {
            Some(e) if e != 0 => e,
            _ => crate::ipc::new_epoch(),
        };
        Ok(Process {
            spec,
            args,
            launch_text,
            settings,
            epoch,
            started_ns: crate::clock::monotonic_ns(),
        })
    }

    /// The process's entry in the topology table.
    pub fn spec(&self) -> &'static ProcessSpec {
        self.spec
    }

    /// The process name ("sensor", ...), as in file and section names.
    pub fn name(&self) -> &'static str {
        self.spec.name
    }

    /// The arguments.
    pub fn args(&self) -> &ProcessArgs {
        &self.args
    }

    /// The run directory.
    pub fn run_dir(&self) -> &Path {
        &self.args.run_dir
    }

    /// The iceoryx2 prefix.
    pub fn prefix(&self) -> &str {
        &self.args.prefix
    }

    /// The publisher epoch of this start (`--epoch`, or a fresh one).
    pub fn epoch(&self) -> u32 {
        self.epoch
    }

    /// `[processes.NAME]`.
    pub fn settings(&self) -> &ProcessSettings {
        &self.settings
    }

    /// `processes.NAME.deadline_us` in ns.
    pub fn deadline_ns(&self) -> u64 {
        u64::from(self.settings.deadline_us) * 1_000
    }

    /// The effective launch file as it was handed to this process.
    pub fn launch_text(&self) -> &str {
        &self.launch_text
    }

    /// The launch file deserialised into the caller's own struct of the
    /// sections it needs (unknown sections are ignored unless `T` denies
    /// them). An error exits with [`EXIT_USAGE`].
    pub fn config<T: DeserializeOwned>(&self) -> anyhow::Result<T> {
        parse_toml(&self.launch_text, &self.args.launch)
    }

    /// Applies `[processes.NAME]`'s real-time settings ([`crate::rt::apply`]:
    /// refused settings are warned about and skipped) and writes
    /// `NAME.rt.json`. Call before any thread is spawned.
    pub fn apply_rt(&self) -> anyhow::Result<RtReport> {
        let report = crate::rt::apply(&crate::rt::settings_of(&self.settings));
        self.write_json("rt.json", &report)?;
        Ok(report)
    }

    /// The iceoryx2 node of this process (named after it) on the run's prefix.
    pub fn node(&self) -> anyhow::Result<IpcNode> {
        Ok(IpcNode::new(self.name(), Some(&self.args.prefix))?)
    }

    /// Writes `NAME.ready` (the pid): every port of this process exists.
    pub fn write_ready(&self) -> anyhow::Result<()> {
        self.write_file("ready", format!("{}\n", std::process::id()).as_bytes())
    }

    /// Writes `NAME.<hist>.hgrm` for every histogram and `NAME.hist.json`.
    pub fn write_histograms(&self, timers: &StageTimers) -> anyhow::Result<()> {
        // The loop is over: what follows allocates (see `alloc_count`).
        crate::alloc_count::freeze();
        timers.write_histograms(self.run_dir(), self.name())?;
        Ok(())
    }

    /// Writes `NAME.counters.json`.
    /// Adds `allocations_after_warmup` and its companions
    /// ([`crate::alloc_count::annotate`]) to an object, and the CPU time
    /// the process used, `cpu_s`, over its life, `wall_s` (their ratio is
    /// its share of one CPU).
    pub fn write_counters<C: Serialize>(&self, counters: &C) -> anyhow::Result<()> {
        let mut value = serde_json::to_value(counters)?;
        crate::alloc_count::annotate(&mut value);
        if let Some(obj) = value.as_object_mut() {
            let wall = crate::clock::monotonic_ns().saturating_sub(self.started_ns) as f64 * 1e-9;
            obj.insert("cpu_s".into(), own_cpu_s().into());
            obj.insert("wall_s".into(), wall.into());
        }
        self.write_json("counters.json", &value)
    }

    /// Writes `RUN_DIR/NAME.<suffix>` as pretty JSON.
    pub fn write_json<C: Serialize>(&self, suffix: &str, value: &C) -> anyhow::Result<()> {
        let mut text = serde_json::to_string_pretty(value)?;
        text.push('\n');
        self.write_file(suffix, text.as_bytes())
    }

    /// Writes `RUN_DIR/NAME.<suffix>` whole: to a temporary name, then renamed.
    pub fn write_file(&self, suffix: &str, bytes: &[u8]) -> anyhow::Result<()> {
        let path = self.path(suffix);
        let tmp = self
            .run_dir()
            .join(format!(".{}.{suffix}.tmp", self.name()));
        std::fs::write(&tmp, bytes)
            .and_then(|()| std::fs::rename(&tmp, &path))
            .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))
    }

    /// `RUN_DIR/NAME.<suffix>`.
    pub fn path(&self, suffix: &str) -> PathBuf {
        self.run_dir().join(format!("{}.{suffix}", self.name()))
    }
}

fn parse_toml<T: DeserializeOwned>(text: &str, path: &Path) -> anyhow::Result<T> {
    toml::from_str(text).map_err(|e| {
        ExitError::new(
            EXIT_USAGE,
            anyhow::anyhow!("launch file {}: {e}", path.display()),
        )
        .into()
    })
}

/// A condition reported at most once per [`WARN_INTERVAL_NS`]: the first
/// occurrence is reported at once, later ones are counted and reported with
/// the next line that is due. Never allocates.
#[derive(Debug, Clone, Copy, Default)]
pub struct RateLimited {
    last_line_ns: Option<u64>,
    pending: u64,
}

impl RateLimited {
    /// Counts one occurrence at `now_ns`; returns `Some(n)` when a line is
    /// due, `n` being the occurrences since the last line (this one included).
    pub fn hit(&mut self, now_ns: u64) -> Option<u64> {
        self.pending += 1;
        let due = match self.last_line_ns {
            Some(t) => now_ns.saturating_sub(t) >= WARN_INTERVAL_NS,
            None => true,
        };
        if due {
            self.last_line_ns = Some(now_ns);
            let n = self.pending;
            self.pending = 0;
            Some(n)
        } else {
            None
        }
    }
}

/// Rejected input samples per [`Reject`] reason (`Serialize`s as an object
/// keyed by [`Reject::name`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RejectCounts {
    counts: [u64; 6],
}

/// The name of each [`Reject`] reason, as `rejected_by_reason` keys it.
pub const REJECT_NAMES: [&str; 6] = [
    "non-finite",
    "out-of-range",
    "stale",
    "out-of-order",
    "foreign-epoch",
    "bad-stamp",
];

impl RejectCounts {
    /// Counts one rejection.
    pub fn count(&mut self, r: &Reject) {
        let i = match r {
            Reject::NonFinite(_) => 0,
            Reject::OutOfRange(_) => 1,
            Reject::Stale => 2,
            Reject::OutOfOrder => 3,
            Reject::ForeignEpoch => 4,
            Reject::BadStamp => 5,
        };
        self.counts[i] += 1;
    }

    /// All rejections.
    pub fn total(&self) -> u64 {
        self.counts.iter().sum()
    }
}

impl Serialize for RejectCounts {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let mut m = s.serialize_map(Some(REJECT_NAMES.len()))?;
        for (name, n) in REJECT_NAMES.iter().zip(self.counts) {
            m.serialize_entry(name, &n)?;
        }
        m.end()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rate_limit_reports_first_then_once_per_interval() {
        let mut r = RateLimited::default();
        assert_eq!(r.hit(10), Some(1));
        assert_eq!(r.hit(20), None);
        assert_eq!(r.hit(30), None);
        assert_eq!(r.hit(10 + WARN_INTERVAL_NS), Some(3));
        assert_eq!(r.hit(11 + WARN_INTERVAL_NS), None);
    }

    #[test]
    fn reject_counts_serialise_by_name() {
        let mut c = RejectCounts::default();
        c.count(&Reject::Stale);
        c.count(&Reject::NonFinite("x"));
        c.count(&Reject::Stale);
        assert_eq!(c.total(), 3);
        let v = serde_json::to_value(c).unwrap();
        assert_eq!(v["stale"], 2);
        assert_eq!(v["non-finite"], 1);
        assert_eq!(v["bad-stamp"], 0);
    }

    #[test]
    fn args_parse_and_bad_args_are_usage_errors() {
        let a = ProcessArgs::try_parse_from([
            "x",
            "--launch",
            "l.toml",
            "--run-dir",
            "d",
            "--prefix",
            "p_",
            "--epoch",
            "7",
        ])
        .unwrap();
        assert_eq!(a.epoch, Some(7));
        assert_eq!(a.prefix, "p_");
        let e = ProcessArgs::try_parse_from(["x", "--launch", "l.toml", "--epoch", "minus"])
            .unwrap_err();
        assert_eq!(e.exit_code(), 2);
    }
}
