//! The topology of the stack, in one table: every process, its binary, the
//! services it reads and writes, its start order and its default placement.
//!
//! Everything that needs to know which processes exist reads [`PROCESSES`]:
//! the supervisor (what to start, in which order, what to watch), the
//! recorder (what to record), the benchmark, the report, `stillwater
//! inject`, the launch file's `[processes.NAME]` sections and the
//! documentation's table. Adding a process is one entry here (and its
//! binary).
//!
//! The data path of one sample, as the table's inputs and outputs say:
//!
//! ```text
//! sim-hardware ─hw/raw─▶ sensor ─sense/sample─▶ estimator ─est/state─▶
//!     controller ─ctrl/torque─▶ allocator ─hw/winch-cmd─▶ sim-hardware
//! ```
//!
//! Beside it, the operator's channel: `op/command` comes from outside the
//! stack (`stillwater cmd`, [`EXTERNAL_INPUTS`]), the controller polls it
//! once per cycle and answers on `op/status`. With the standby chain on,
//! each controller also polls the other chain's `ctrl/torque` after its
//! cycle: the surfaces it starts from when it tracks (`docs/redundancy.md`).

use serde::{Deserialize, Serialize};

mod settings;
pub use settings::{
    ProcessSettings, ProcessesConfig, RedundancyConfig, SettingError, DEFAULT_WARM_LEAD_US,
    MAX_WARM_LEAD_US,
};

use crate::services::{
    B_CTRL_TORQUE, B_EST_STATE, B_HW_WINCH_CMD, B_OP_STATUS, B_SENSE_SAMPLE, CTRL_TORQUE,
    DIAG_STATS, EST_STATE, HW_HEADING, HW_RAW, HW_STATE, HW_TRUTH, HW_WINCH_CMD, OP_COMMAND,
    OP_STATUS, SENSE_SAMPLE,
};

/// `sim-hardware`: the clock and the physics (or the real drivers).
pub const SIM_HARDWARE: &str = "sim-hardware";
/// `sensor`: calibration and channel checks.
pub const SENSOR: &str = "sensor";
/// `estimator`: the attitude estimator.
pub const ESTIMATOR: &str = "estimator";
/// `controller`: the reference and the control law.
pub const CONTROLLER: &str = "controller";
/// `allocator`: the tension distribution.
pub const ALLOCATOR: &str = "allocator";
/// `recorder`: the trace, off the control path.
pub const RECORDER: &str = "recorder";
/// `sensor-b`: the standby chain's sensor stage (`stillwater-sensor`).
pub const SENSOR_B: &str = "sensor-b";
/// `estimator-b`: the standby chain's estimator.
pub const ESTIMATOR_B: &str = "estimator-b";
/// `controller-b`: the standby chain's controller.
pub const CONTROLLER_B: &str = "controller-b";
/// `allocator-b`: the standby chain's allocator.
pub const ALLOCATOR_B: &str = "allocator-b";

/// The two control chains between the hardware's samples and its drives.
/// The primary runs always; the standby (`[redundancy] standby`) computes
/// the same commands from the same samples, at lower priorities, and the
/// drives take its command in a cycle whose primary command is missing,
/// late or refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Chain {
    /// `sensor`, `estimator`, `controller`, `allocator`.
    Primary,
    /// `sensor-b`, `estimator-b`, `controller-b`, `allocator-b`.
    Standby,
}

impl Chain {
    /// Both chains, primary first.
    pub const BOTH: [Chain; 2] = [Chain::Primary, Chain::Standby];

    /// 0 for the primary, 1 for the standby.
    pub fn index(self) -> usize {
        match self {
            Chain::Primary => 0,
            Chain::Standby => 1,
        }
    }

    /// The other chain.
    pub fn other(self) -> Chain {
        match self {
            Chain::Primary => Chain::Standby,
            Chain::Standby => Chain::Primary,
        }
    }

    /// "primary" or "standby".
    pub fn name(self) -> &'static str {
        match self {
            Chain::Primary => "primary",
            Chain::Standby => "standby",
        }
    }
}

/// What a process is to the rest of the stack.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// The hardware behind the seam: owns the clock, samples the sensors,
    /// applies the winch commands. Started last (the chain must listen
    /// first) and ends the run by itself.
    Hardware,
    /// A stage of the control path: woken by its one input, publishes its
    /// one output.
    Stage,
    /// Off the control path: polls what it reads, publishes nothing the
    /// control path needs.
    Observer,
}

/// The placement a process gets when the launch file says nothing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DefaultPlacement {
    /// SCHED_FIFO (true) or SCHED_OTHER.
    pub realtime: bool,
    /// SCHED_FIFO priority.
    pub priority: u8,
    /// CPUs it may run on; empty: any.
    pub cpus: &'static [usize],
    /// `mlockall`.
    pub mlockall: bool,
    /// A stage's warm-up lead (µs, 0: none; `processes.NAME.warm_lead_us`).
    pub warm_lead_us: u32,
    /// Keep its CPUs out of the idle halt (`processes.NAME.keep_awake`).
    pub keep_awake: bool,
}

/// One process of the stack.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ProcessSpec {
    /// Its name: file names in the run directory, `[processes.NAME]`,
    /// log lines, `stillwater inject NAME`.
    pub name: &'static str,
    /// Its code in `diag/stats` samples (`Stats::process`), never 0.
    pub code: u32,
    /// What it is to the rest of the stack.
    pub role: Role,
    /// Its binary's process: `stillwater-PROGRAM` (the standby's stages run
    /// their primary's binary under their own name, `--name`).
    pub program: &'static str,
    /// The chain of a stage; `None` for the hardware and the observers.
    pub chain: Option<Chain>,
    /// The services it subscribes to; the first one wakes it (a stage),
    /// the others it polls.
    pub inputs: &'static [&'static str],
    /// The services it publishes; the first one is its control-path output
    /// (a stage).
    pub outputs: &'static [&'static str],
    /// Start order: lower starts first; each waits for the one before to
    /// be ready.
    pub start_order: u8,
    /// Its placement when the launch file says nothing.
    pub placement: DefaultPlacement,
}

impl ProcessSpec {
    /// The binary of this process (next to the `stillwater` binary).
    pub fn binary(&self) -> String {
        binary_name(self.program)
    }

    /// True for a stage of the standby chain (started only with
    /// `[redundancy] standby = true`).
    pub fn is_standby(&self) -> bool {
        self.chain == Some(Chain::Standby)
    }

    /// `Some(phase)` for a stage that polls its input at `phase` after each
    /// tick instead of waiting on its listener (the standby's sensor,
    /// [`STANDBY_POLL_PHASE`]).
    pub fn input_poll_phase(&self) -> Option<std::time::Duration> {
        (self.name == SENSOR_B).then_some(STANDBY_POLL_PHASE)
    }

    /// True for the processes on the control path (the hardware and the
    /// stages), whose outage the drives see.
    pub fn on_control_path(&self) -> bool {
        self.role != Role::Observer
    }
}

/// The binary of process `name`: `stillwater-NAME`.
pub fn binary_name(name: &str) -> String {
    format!("stillwater-{name}")
}

/// The placement of the control path: one CPU (the second), priorities
/// falling along the data path. The clock runs highest, then each stage
/// above the one it feeds, so a stage that becomes ready pre-empts the one
/// that fed it only when that one is done with its cycle. On a 2-CPU
/// machine one CPU for the chain gives by far the lowest latency (waking an
/// idle CPU costs more than a whole hop on the same one; docs/BENCHMARKS.md).
/// The standby chain runs on the other CPU ([`standby`]).
const fn chain(priority: u8) -> DefaultPlacement {
    DefaultPlacement {
        realtime: true,
        priority,
        cpus: &[1],
        mlockall: true,
        warm_lead_us: 0,
        keep_awake: false,
    }
}

/// [`chain`] for the clock (the hardware): it keeps the chain's CPU out of
/// the idle halt ([`settings::ProcessSettings::keep_awake`]), on which a
/// virtual CPU hands its core to the host between cycles and wakes to
/// cold caches (`docs/BENCHMARKS.md`, "The chain's CPU kept out of the
/// halt").
const fn clock(priority: u8) -> DefaultPlacement {
    DefaultPlacement {
        keep_awake: true,
        ..chain(priority)
    }
}

/// [`chain`] for a primary stage: with the warm-up before each sample
/// ([`settings::DEFAULT_WARM_LEAD_US`]).
const fn chain_stage(priority: u8) -> DefaultPlacement {
    DefaultPlacement {
        warm_lead_us: settings::DEFAULT_WARM_LEAD_US,
        ..chain(priority)
    }
}

/// The placement of the standby chain: the first CPU, beside the
/// recorder and the supervisor (which it pre-empts), priorities falling
/// along its data path below every primary stage. Off the primary's CPU
/// it leaves the primary's caches alone; its sensor polls `hw/raw`
/// ([`STANDBY_POLL_PHASE`]) instead of listening, so the hardware's
/// publish wakes the primary sensor alone, and its commands wake the
/// drives only while it serves
/// ([`crate::services::wake_only_flagged`]).
const fn standby(priority: u8) -> DefaultPlacement {
    DefaultPlacement {
        realtime: true,
        priority,
        cpus: &[0],
        mlockall: true,
        warm_lead_us: 0,
        keep_awake: false,
    }
}

/// When the standby's sensor looks for the hardware's sample: this long
/// after the tick of the newest one plus a period. The hardware publishes
/// `hw/raw` within a few µs of its tick; the standby's command then comes
/// a few hundred µs before the drives' failover time.
pub const STANDBY_POLL_PHASE: std::time::Duration = std::time::Duration::from_micros(50);

/// Every process of the stack, in data-path order (the hardware first),
/// the recorder last.
pub const PROCESSES: &[ProcessSpec] = &[
    ProcessSpec {
        name: SIM_HARDWARE,
        program: SIM_HARDWARE,
        chain: None,
        code: 1,
        role: Role::Hardware,
        inputs: &[HW_WINCH_CMD, B_HW_WINCH_CMD],
        outputs: &[HW_RAW, HW_HEADING, HW_TRUTH, HW_STATE, DIAG_STATS],
        start_order: 9,
        placement: clock(90),
    },
    ProcessSpec {
        name: SENSOR,
        program: SENSOR,
        chain: Some(Chain::Primary),
        code: 2,
        role: Role::Stage,
        inputs: &[HW_RAW],
        outputs: &[SENSE_SAMPLE, DIAG_STATS],
        start_order: 1,
        placement: chain_stage(85),
    },
    ProcessSpec {
        name: ESTIMATOR,
        program: ESTIMATOR,
        chain: Some(Chain::Primary),
        code: 3,
        role: Role::Stage,
        inputs: &[SENSE_SAMPLE, HW_HEADING],
        outputs: &[EST_STATE, DIAG_STATS],
        start_order: 2,
        placement: chain_stage(84),
    },
    ProcessSpec {
        name: CONTROLLER,
        program: CONTROLLER,
        chain: Some(Chain::Primary),
        code: 4,
        role: Role::Stage,
        inputs: &[EST_STATE, OP_COMMAND, B_CTRL_TORQUE],
        outputs: &[CTRL_TORQUE, OP_STATUS, DIAG_STATS],
        start_order: 3,
        placement: chain_stage(83),
    },
    ProcessSpec {
        name: ALLOCATOR,
        program: ALLOCATOR,
        chain: Some(Chain::Primary),
        code: 5,
        role: Role::Stage,
        inputs: &[CTRL_TORQUE],
        outputs: &[HW_WINCH_CMD, DIAG_STATS],
        start_order: 4,
        placement: chain_stage(82),
    },
    ProcessSpec {
        name: RECORDER,
        program: RECORDER,
        chain: None,
        code: 6,
        role: Role::Observer,
        // the join's four and the operator's answers; the recording takes
        // every other service too
        inputs: &[
            HW_TRUTH,
            EST_STATE,
            CTRL_TORQUE,
            HW_WINCH_CMD,
            OP_STATUS,
            HW_RAW,
            HW_HEADING,
            SENSE_SAMPLE,
            HW_STATE,
            OP_COMMAND,
            DIAG_STATS,
        ],
        outputs: &[],
        start_order: 0,
        placement: DefaultPlacement {
            realtime: false,
            priority: 1,
            cpus: &[0],
            mlockall: false,
            warm_lead_us: 0,
            keep_awake: false,
        },
    },
    ProcessSpec {
        name: SENSOR_B,
        program: SENSOR,
        chain: Some(Chain::Standby),
        code: 7,
        role: Role::Stage,
        inputs: &[HW_RAW],
        outputs: &[B_SENSE_SAMPLE, DIAG_STATS],
        start_order: 5,
        placement: standby(75),
    },
    ProcessSpec {
        name: ESTIMATOR_B,
        program: ESTIMATOR,
        chain: Some(Chain::Standby),
        code: 8,
        role: Role::Stage,
        inputs: &[B_SENSE_SAMPLE, HW_HEADING],
        outputs: &[B_EST_STATE, DIAG_STATS],
        start_order: 6,
        placement: standby(74),
    },
    ProcessSpec {
        name: CONTROLLER_B,
        program: CONTROLLER,
        chain: Some(Chain::Standby),
        code: 9,
        role: Role::Stage,
        inputs: &[B_EST_STATE, OP_COMMAND, CTRL_TORQUE],
        outputs: &[B_CTRL_TORQUE, B_OP_STATUS, DIAG_STATS],
        start_order: 7,
        placement: standby(73),
    },
    ProcessSpec {
        name: ALLOCATOR_B,
        program: ALLOCATOR,
        chain: Some(Chain::Standby),
        code: 10,
        role: Role::Stage,
        inputs: &[B_CTRL_TORQUE],
        outputs: &[B_HW_WINCH_CMD, DIAG_STATS],
        start_order: 8,
        placement: standby(72),
    },
];

/// Services published from outside the stack: the operator's commands
/// (`stillwater cmd`, or the crew's own console).
pub const EXTERNAL_INPUTS: &[&str] = &[OP_COMMAND];

/// The process called `name`.
pub fn process(name: &str) -> Option<&'static ProcessSpec> {
    PROCESSES.iter().find(|p| p.name == name)
}

/// The process with `diag/stats` code `code`.
pub fn by_code(code: u32) -> Option<&'static ProcessSpec> {
    PROCESSES.iter().find(|p| p.code == code)
}

/// Every process name, in table order.
pub fn names() -> impl Iterator<Item = &'static str> {
    PROCESSES.iter().map(|p| p.name)
}

/// The processes in the order they are started.
pub fn start_order() -> Vec<&'static ProcessSpec> {
    let mut v: Vec<_> = PROCESSES.iter().collect();
    v.sort_by_key(|p| p.start_order);
    v
}

/// The processes of the primary control path (the hardware and the
/// primary chain's stages), in data-path order.
pub fn control_path() -> impl Iterator<Item = &'static ProcessSpec> {
    PROCESSES
        .iter()
        .filter(|p| p.on_control_path() && !p.is_standby())
}

/// The stages of `chain`, in data-path order.
pub fn chain_stages(chain: Chain) -> impl Iterator<Item = &'static ProcessSpec> {
    PROCESSES.iter().filter(move |p| p.chain == Some(chain))
}

/// The process of the control path (either chain) that publishes
/// `service`.
pub fn publisher_of(service: &str) -> Option<&'static ProcessSpec> {
    PROCESSES
        .iter()
        .filter(|p| p.on_control_path())
        .find(|p| p.outputs.contains(&service))
}

/// The stage of the other chain that does what `spec` does (`sensor` and
/// `sensor-b`); `None` for the hardware and the observers.
pub fn twin(spec: &ProcessSpec) -> Option<&'static ProcessSpec> {
    let chain = spec.chain?;
    chain_stages(chain.other()).find(|p| p.program == spec.program)
}

/// The hardware process (the one with [`Role::Hardware`]).
pub fn hardware() -> &'static ProcessSpec {
    PROCESSES
        .iter()
        .find(|p| p.role == Role::Hardware)
        .expect("the table has a hardware process")
}

/// The number of CPUs configured on this machine.
pub fn cpu_count() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
        .max(
            std::fs::read_to_string("/sys/devices/system/cpu/present")
                .ok()
                .and_then(|s| {
                    s.trim()
                        .rsplit(['-', ','])
                        .next()
                        .and_then(|x| x.parse::<usize>().ok())
                })
                .map_or(1, |last| last + 1),
        )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_and_codes_are_unique_and_codes_not_zero() {
        for (i, a) in PROCESSES.iter().enumerate() {
            assert_ne!(a.code, 0, "{}", a.name);
            for b in &PROCESSES[i + 1..] {
                assert_ne!(a.name, b.name);
                assert_ne!(a.code, b.code);
                assert_ne!(a.start_order, b.start_order);
            }
            assert_eq!(by_code(a.code), Some(a));
            assert_eq!(process(a.name), Some(a));
        }
    }

    #[test]
    fn each_chain_is_one_path_from_the_samples_to_the_drives() {
        // From the hardware's samples, each chain's outputs feed exactly
        // one stage of the same chain until its last stage's output, which
        // the hardware takes: every stage of the chain once, in table
        // order, each doing what its twin of the other chain does.
        let hw = hardware();
        for chain in Chain::BOTH {
            let stages: Vec<_> = chain_stages(chain).collect();
            let mut out = hw.outputs[0];
            let mut visited = vec![];
            loop {
                let next: Vec<_> = stages.iter().filter(|p| p.inputs[0] == out).collect();
                if next.is_empty() {
                    break;
                }
                assert_eq!(
                    next.len(),
                    1,
                    "{out} feeds one stage of the {chain:?} chain"
                );
                assert!(!visited.contains(&next[0].name), "{} twice", next[0].name);
                visited.push(next[0].name);
                out = next[0].outputs[0];
            }
            assert!(
                hw.inputs.contains(&out),
                "the {chain:?} chain ends at the drives"
            );
            assert_eq!(visited, stages.iter().map(|p| p.name).collect::<Vec<_>>());
            for p in &stages {
                assert_eq!(p.role, Role::Stage);
                let t = twin(p).expect("a twin");
                assert_eq!((t.program, twin(t).unwrap().name), (p.program, p.name));
                assert_eq!(p.inputs.len(), t.inputs.len());
                assert_eq!(p.outputs.len(), t.outputs.len());
                for i in p.inputs.iter().filter(|i| !EXTERNAL_INPUTS.contains(i)) {
                    assert!(publisher_of(i).is_some(), "{i} has a publisher");
                }
            }
        }
        // The primary control path is the hardware and the primary chain.
        let primary: Vec<_> = control_path().map(|p| p.name).collect();
        assert_eq!(
            primary,
            [SIM_HARDWARE, SENSOR, ESTIMATOR, CONTROLLER, ALLOCATOR]
        );
    }

    #[test]
    fn the_standby_runs_below_every_primary_stage_on_the_other_cpu() {
        let lowest_primary = chain_stages(Chain::Primary)
            .map(|p| p.placement.priority)
            .min()
            .unwrap();
        for p in chain_stages(Chain::Standby) {
            assert!(p.placement.priority < lowest_primary, "{}", p.name);
            assert_ne!(p.placement.cpus, twin(p).unwrap().placement.cpus);
            assert_eq!(p.binary(), twin(p).unwrap().binary());
        }
    }

    #[test]
    fn the_hardware_starts_last_and_the_observer_first() {
        let order = start_order();
        assert_eq!(order.last().unwrap().role, Role::Hardware);
        assert_eq!(order[0].role, Role::Observer);
    }
}
