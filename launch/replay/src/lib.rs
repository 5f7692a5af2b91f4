//! `stillwater replay`: a run's recording through the stage code again.
//!
//! The recorded samples of the replaced processes (always sim-hardware,
//! which stands for the physical world; any of the stages besides) are
//! taken as they were, cycle by cycle; the other stages are the same stage
//! structs as the processes run (built by `launch_lockstep::build` from the
//! recording's own launch file), chained in lockstep on the recorded
//! clock, and each computes from what its upstream gives it: the recorded
//! output of a replaced stage, else the replayed one. Each replayed output
//! is compared, field by field and bit for bit, with the one the stack
//! published for that cycle.
//!
//! Why lockstep and not the processes: the stages are pure (no clock, no
//! IO), so the same inputs in the same order give the same outputs, and a
//! comparison bit for bit means something only if the replay itself is
//! deterministic. The processes would add the one thing a replay cannot
//! reproduce, the scheduler: which sample a stage finds queued when it
//! wakes, what is stale by its clock. What the scheduler decided in the
//! recorded run is in the recording instead and the replay follows it:
//!
//! - a stage steps on cycle `c` exactly when the recording has its output
//!   for `c` (a stage that skipped a cycle after a stall skips it here too),
//!   with `now` the stamp of that output (the stages put `now` in the
//!   header only);
//! - a heading sample is fused before the first estimator step whose stamp
//!   comes after the heading's own (the estimator polls it once between two
//!   steps, at its warm-up's wake or right before the next step);
//! - an operator's command, and each status the controller published, is
//!   judged between the two steps of the controller it was published
//!   between (by stamps), at the answer's stamp;
//! - while the standby chain's command serves (after a failover), the
//!   primary's controller tracks it: before such a step it takes the
//!   newest of the standby controller's torques (`/b/ctrl/torque`)
//!   stamped before its own output and after the last one it took, as its
//!   process drains the polled port before the step (the two stamps
//!   cannot tell apart a torque published within the step's own µs);
//! - a publisher whose epoch changes restarted: its stage is built again
//!   with the new epoch, as the supervisor started it again. What a
//!   restarted process takes over from its predecessor (the controller's
//!   pointing, the hardware's plant) is not replayed: a divergence after a
//!   restart names the restart.

use std::collections::BTreeMap;

use allocator::AllocatorStage;
use controller::ControllerStage;
use estimator::EstimatorStage;
use launch_config::LaunchConfig;
use launch_lockstep::build;
use recorder::recording::schema::{differences, fields, Field};
use recorder::recording::{Channel, Rec, Recorded, Recording};
use sensor::SensorStage;
use serde::Serialize;
use shared_types::{
    EstState, OpCommand, OpStatus, RawHw, SenseSample, TorqueCmd, WinchCmd, PERIOD_NS,
};

/// The processes a replay may take from the recording, in chain order.
pub const PROCESSES: [&str; 5] = [
    "sim-hardware",
    "sensor",
    "estimator",
    "controller",
    "allocator",
];

/// What `--replace` names, checked: sim-hardware always, and the stages
/// to take as recorded (`replaced[i]` for stage `i` of sensor, estimator,
/// controller, allocator).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Replace {
    pub stages: [bool; 4],
}

impl Replace {
    /// Parses a comma-separated list of process names.
    pub fn parse(list: &str) -> Result<Replace, String> {
        let mut r = Replace::default();
        let mut hw = false;
        for name in list.split(',').map(str::trim).filter(|s| !s.is_empty()) {
            match PROCESSES.iter().position(|p| *p == name) {
                Some(0) => hw = true,
                Some(i) => r.stages[i - 1] = true,
                None => {
                    return Err(format!(
                        "--replace: unknown process {name:?} (one of {})",
                        PROCESSES.join(", ")
                    ))
                }
            }
        }
        if !hw {
            return Err(
                "--replace must name sim-hardware: the plant is not simulated again, its \
                 recorded readings are what the stages compute from"
                    .into(),
            );
        }
        if r.stages.iter().all(|&x| x) {
            return Err("--replace names every stage: there is nothing left to replay".into());
        }
        Ok(r)
    }

    /// The names replaced and computed.
    pub fn names(&self) -> (Vec<&'static str>, Vec<&'static str>) {
        let mut replaced = vec![PROCESSES[0]];
        let mut computed = Vec::new();
        for (i, &r) in self.stages.iter().enumerate() {
            if r {
                replaced.push(PROCESSES[i + 1]);
            } else {
                computed.push(PROCESSES[i + 1]);
            }
        }
        (replaced, computed)
    }
}

/// The first difference found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Divergence {
    pub cycle: u64,
    /// Scenario time of the cycle (s).
    pub t_s: f64,
    /// The service whose replayed sample differs (`est/state`, ...).
    pub service: &'static str,
    /// The first field that differs (`theta_rad[1]`), or "no input" /
    /// "not recorded".
    pub field: String,
    pub recorded: String,
    pub replayed: String,
    /// Elements of the sample that differ.
    pub fields_differing: usize,
    /// The last restart of the process before this cycle, if any.
    pub after_restart: Option<Restart>,
    /// The last gap of the recording before this cycle, if any.
    pub after_gap: Option<Gap>,
}

/// Cycles the recording lacks (the recorder was down, or its buffers
/// overflowed): the stages stepped on them in the run, the replay cannot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Gap {
    /// The first cycle missing.
    pub from_cycle: u64,
    pub cycles: u64,
}

/// A restart seen in the recording (a new epoch of a publisher).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Restart {
    pub process: &'static str,
    /// The first cycle of the new epoch.
    pub cycle: u64,
    pub epoch: u32,
}

/// One service's figures.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct ServiceFigures {
    /// Samples compared.
    pub compared: u64,
    /// Of those, samples that differ.
    pub divergent: u64,
    /// Recorded samples the replay could not compute (its input was not
    /// there: an upstream stage did not produce that cycle in the replay).
    pub no_input: u64,
}

/// The outcome of a replay.
#[derive(Debug, Clone, Serialize)]
pub struct Outcome {
    pub replaced: Vec<&'static str>,
    pub computed: Vec<&'static str>,
    /// Hardware cycles replayed.
    pub cycles: u64,
    /// Every replayed sample equals its recorded one, bit for bit.
    pub identical: bool,
    /// Cycles with a difference in any service.
    pub divergent_cycles: u64,
    pub first: Option<Divergence>,
    pub services: BTreeMap<&'static str, ServiceFigures>,
    pub restarts: Vec<Restart>,
    pub gaps: Vec<Gap>,
}

/// The samples one replayed cycle produced (for a recording of the replay).
#[derive(Debug, Default)]
pub struct Cycle {
    pub raw: Option<RawHw>,
    pub sense: Option<SenseSample>,
    pub est: Option<EstState>,
    pub torque: Option<TorqueCmd>,
    pub cmd: Option<WinchCmd>,
    pub status: Vec<OpStatus>,
}

/// The recorded samples of one service by cycle (the first of each cycle,
/// as the recorder's join keeps it), with the epochs' changes.
struct ByCycle<T> {
    map: BTreeMap<u64, T>,
}

impl<T: Recorded + Copy> ByCycle<T> {
    fn new(v: &[Rec<T>]) -> Self {
        let mut map = BTreeMap::new();
        for r in v {
            map.entry(r.sample.header().cycle).or_insert(r.sample);
        }
        ByCycle { map }
    }

    fn get(&self, c: u64) -> Option<&T> {
        self.map.get(&c)
    }
}

/// One computed stage: its struct (built at its first recorded output,
/// again at each new epoch), the comparison's figures.
struct Slot<S> {
    stage: Option<S>,
    epoch: Option<u32>,
    process: &'static str,
    service: &'static str,
    fields: Vec<Field>,
    last_restart: Option<Restart>,
}

impl<S> Slot<S> {
    fn new(process: &'static str, service: &'static str, channel: Channel) -> Self {
        Slot {
            stage: None,
            epoch: None,
            process,
            service,
            fields: fields(channel),
            last_restart: None,
        }
    }

    /// The stage for a recorded output of `epoch` at `cycle`: built with
    /// `make` at the first, and again at a new epoch (a restart).
    fn stage_for(
        &mut self,
        epoch: u32,
        cycle: u64,
        restarts: &mut Vec<Restart>,
        make: impl FnOnce(u32) -> anyhow::Result<S>,
    ) -> anyhow::Result<Parts<'_, S>> {
        if self.epoch != Some(epoch) || self.stage.is_none() {
            if self.epoch.is_some() {
                let r = Restart {
                    process: self.process,
                    cycle,
                    epoch,
                };
                restarts.push(r);
                self.last_restart = Some(r);
            }
            self.stage = Some(make(epoch)?);
            self.epoch = Some(epoch);
        }
        let Slot {
            stage,
            service,
            fields,
            last_restart,
            process,
            ..
        } = self;
        // built just above if it was not
        let stage = stage
            .as_mut()
            .ok_or_else(|| anyhow::anyhow!("{process}: no stage"))?;
        Ok(Parts {
            stage,
            service,
            fields,
            last_restart: *last_restart,
        })
    }
}

/// A slot's stage with what its comparison needs.
struct Parts<'a, S> {
    stage: &'a mut S,
    service: &'static str,
    fields: &'a [Field],
    last_restart: Option<Restart>,
}

/// The comparison's state across services.
struct Judge {
    services: BTreeMap<&'static str, ServiceFigures>,
    first: Option<Divergence>,
    divergent_cycle: Option<u64>,
    divergent_cycles: u64,
    last_gap: Option<Gap>,
}

impl Judge {
    fn mark_cycle(&mut self, cycle: u64) {
        if self.divergent_cycle != Some(cycle) {
            self.divergent_cycle = Some(cycle);
            self.divergent_cycles += 1;
        }
    }

    fn compare<T: Recorded>(
        &mut self,
        service: &'static str,
        fields: &[Field],
        recorded: &T,
        replayed: &T,
        after_restart: Option<Restart>,
    ) {
        let f = self.services.entry(service).or_default();
        f.compared += 1;
        let (d, n) = differences(
            fields,
            bytemuck::bytes_of(recorded),
            bytemuck::bytes_of(replayed),
            &[],
        );
        if let Some(d) = d {
            f.divergent += 1;
            let cycle = recorded.header().cycle;
            self.mark_cycle(cycle);
            self.first.get_or_insert(Divergence {
                cycle,
                t_s: cycle as f64 * PERIOD_NS as f64 * 1e-9,
                service,
                field: d.field,
                recorded: d.a,
                replayed: d.b,
                fields_differing: n,
                after_restart,
                after_gap: self.last_gap,
            });
        }
    }

    fn no_input(
        &mut self,
        service: &'static str,
        cycle: u64,
        upstream: &str,
        after: Option<Restart>,
    ) {
        self.services.entry(service).or_default().no_input += 1;
        self.mark_cycle(cycle);
        self.first.get_or_insert(Divergence {
            cycle,
            t_s: cycle as f64 * PERIOD_NS as f64 * 1e-9,
            service,
            field: "no input".into(),
            recorded: "published".into(),
            replayed: format!("{upstream} produced no sample of this cycle"),
            fields_differing: 0,
            after_restart: after,
            after_gap: self.last_gap,
        });
    }
}

/// Replays `rec` (of a run of `cfg`, its own launch file) with the
/// processes of `replace` taken as recorded; `on_cycle` gets each cycle's
/// samples, replayed or taken, as they come (a recording of the replay,
/// pacing).
pub fn replay(
    rec: &Recording,
    cfg: &LaunchConfig,
    replace: Replace,
    mut on_cycle: impl FnMut(&Cycle) -> anyhow::Result<()>,
) -> anyhow::Result<Outcome> {
    let raw = ByCycle::new(&rec.raw);
    let sense_rec = ByCycle::new(&rec.sense);
    let est_rec = ByCycle::new(&rec.est);
    let torque_rec = ByCycle::new(&rec.torque);
    let cmd_rec = ByCycle::new(&rec.cmd);
    // headings in the order of their stamps
    let mut headings: Vec<_> = rec.heading.iter().map(|r| r.sample).collect();
    headings.sort_by_key(|h| h.header.stamp_ns);
    let mut next_heading = 0usize;
    // the controller's statuses (its answers and its 10 Hz status) in
    // stamp order: each was published between two of its steps
    let mut statuses: Vec<OpStatus> = rec.op_status.iter().map(|r| r.sample).collect();
    statuses.sort_by_key(|s| s.header.stamp_ns);
    let mut next_status = 0usize;
    // the standby controller's torques in stamp order: what the primary's
    // reads while it tracks
    let mut peers: Vec<TorqueCmd> = rec.torque_b.iter().map(|r| r.sample).collect();
    peers.sort_by_key(|t| t.header.stamp_ns);
    let mut next_peer = 0usize;
    let commands: BTreeMap<(u32, u64), OpCommand> = rec
        .op_command
        .iter()
        .map(|r| ((r.sample.issuer_pid, r.sample.header.seq), r.sample))
        .collect();

    let mut sensor: Slot<SensorStage> = Slot::new("sensor", "sense/sample", Channel::Sense);
    let mut estimator: Slot<EstimatorStage> = Slot::new("estimator", "est/state", Channel::Est);
    let mut controller: Slot<ControllerStage> =
        Slot::new("controller", "ctrl/torque", Channel::Torque);
    let mut allocator: Slot<AllocatorStage> = Slot::new("allocator", "hw/winch-cmd", Channel::Cmd);
    let status_fields = fields(Channel::OpStatus);
    let mut restarts = Vec::new();
    let mut judge = Judge {
        services: BTreeMap::new(),
        first: None,
        divergent_cycle: None,
        divergent_cycles: 0,
        last_gap: None,
    };
    let mut gaps = Vec::new();
    let mut prev: Option<u64> = None;
    let [r_sensor, r_est, r_ctrl, r_alloc] = replace.stages;
    let mut cycles = 0u64;
    let mut out = Cycle::default();
    for (&c, raw_c) in &raw.map {
        cycles += 1;
        if let Some(p) = prev.filter(|&p| c > p + 1) {
            let g = Gap {
                from_cycle: p + 1,
                cycles: c - p - 1,
            };
            gaps.push(g);
            judge.last_gap = Some(g);
        }
        prev = Some(c);
        out.raw = Some(*raw_c);
        out.status.clear();

        // sensor
        out.sense = if r_sensor {
            sense_rec.get(c).copied()
        } else {
            match sense_rec.get(c) {
                Some(recorded) => {
                    let p = sensor.stage_for(recorded.header.epoch, c, &mut restarts, |e| {
                        build::sensor(cfg, e)
                    })?;
                    let mine = p.stage.step(raw_c, recorded.header.stamp_ns);
                    judge.compare(p.service, p.fields, recorded, &mine, p.last_restart);
                    Some(mine)
                }
                None => None,
            }
        };

        // estimator (and the headings it fused before its step)
        out.est = if r_est {
            est_rec.get(c).copied()
        } else {
            match (est_rec.get(c), out.sense) {
                (Some(recorded), Some(input)) => {
                    let p = estimator.stage_for(recorded.header.epoch, c, &mut restarts, |e| {
                        build::estimator(cfg, e)
                    })?;
                    while next_heading < headings.len()
                        && headings[next_heading].header.stamp_ns < recorded.header.stamp_ns
                    {
                        p.stage.heading(&headings[next_heading]);
                        next_heading += 1;
                    }
                    let mine = p.stage.step(&input, recorded.header.stamp_ns);
                    judge.compare(p.service, p.fields, recorded, &mine, p.last_restart);
                    Some(mine)
                }
                (Some(_), None) => {
                    judge.no_input(estimator.service, c, "sensor", estimator.last_restart);
                    None
                }
                (None, _) => None,
            }
        };

        // controller (and the operator's commands and statuses after it)
        out.torque = if r_ctrl {
            torque_rec.get(c).copied()
        } else {
            match (torque_rec.get(c), out.est) {
                (Some(recorded), Some(input)) => {
                    let p = controller.stage_for(recorded.header.epoch, c, &mut restarts, |e| {
                        build::controller(cfg, e)
                    })?;
                    // what it published since its last step (before its
                    // first, too), in order: the commands take effect now
                    while next_status < statuses.len()
                        && statuses[next_status].header.stamp_ns < recorded.header.stamp_ns
                    {
                        let status = &statuses[next_status];
                        next_status += 1;
                        if status.header.epoch != recorded.header.epoch {
                            continue; // another instance's, before a restart
                        }
                        let now = status.header.stamp_ns;
                        let answer = if status.command_seq == 0 {
                            p.stage.status(now)
                        } else if let Some(cmd) =
                            commands.get(&(status.issuer_pid, status.command_seq))
                        {
                            p.stage.command(cmd, now)
                        } else {
                            continue; // its command was not recorded
                        };
                        judge.compare("op/status", &status_fields, status, &answer, p.last_restart);
                        out.status.push(answer);
                    }
                    if p.stage.tracks_after(&input.header) {
                        let stamp = recorded.header.stamp_ns;
                        let mut newest = None;
                        while next_peer < peers.len() && peers[next_peer].header.stamp_ns < stamp {
                            newest = Some(&peers[next_peer]);
                            next_peer += 1;
                        }
                        if let Some(peer) = newest {
                            p.stage.observe_peer(peer);
                        }
                    }
                    let mine = p.stage.step(&input, recorded.header.stamp_ns);
                    judge.compare(p.service, p.fields, recorded, &mine, p.last_restart);
                    Some(mine)
                }
                (Some(_), None) => {
                    judge.no_input(controller.service, c, "estimator", controller.last_restart);
                    None
                }
                (None, _) => None,
            }
        };

        // allocator
        out.cmd = if r_alloc {
            cmd_rec.get(c).copied()
        } else {
            match (cmd_rec.get(c), out.torque) {
                (Some(recorded), Some(input)) => {
                    let p = allocator.stage_for(recorded.header.epoch, c, &mut restarts, |e| {
                        build::allocator(cfg, e)
                    })?;
                    let mine = p.stage.step(&input, recorded.header.stamp_ns);
                    judge.compare(p.service, p.fields, recorded, &mine, p.last_restart);
                    Some(mine)
                }
                (Some(_), None) => {
                    judge.no_input(allocator.service, c, "controller", allocator.last_restart);
                    None
                }
                (None, _) => None,
            }
        };
        on_cycle(&out)?;
    }
    let (replaced, computed) = replace.names();
    Ok(Outcome {
        replaced,
        computed,
        cycles,
        identical: judge.first.is_none(),
        divergent_cycles: judge.divergent_cycles,
        first: judge.first,
        services: judge.services,
        restarts,
        gaps,
    })
}

impl Outcome {
    /// What `stillwater replay` prints.
    pub fn summary(&self) -> String {
        let mut s = format!(
            "replayed {} cycles: {} taken as recorded, {} computed again\n",
            self.cycles,
            self.replaced.join(", "),
            self.computed.join(", ")
        );
        for (service, f) in &self.services {
            s += &format!(
                "  {service:<14} {:>8} compared  {:>8} divergent{}\n",
                f.compared,
                f.divergent,
                if f.no_input > 0 {
                    format!("  {} without input", f.no_input)
                } else {
                    String::new()
                }
            );
        }
        for r in &self.restarts {
            s += &format!(
                "  {} restarted at cycle {} (epoch {}): replayed from there with a fresh stage\n",
                r.process, r.cycle, r.epoch
            );
        }
        for g in &self.gaps {
            s += &format!(
                "  the recording lacks cycles {}..{} ({} cycles: the recorder was down or fell behind)\n",
                g.from_cycle,
                g.from_cycle + g.cycles - 1,
                g.cycles
            );
        }
        match &self.first {
            None => {
                let n: u64 = self.services.values().map(|f| f.compared).sum();
                s += &format!(
                    "identical for {} cycles ({n} samples, bit for bit)\n",
                    self.cycles
                );
            }
            Some(d) => {
                s += &format!(
                    "first divergence: cycle {} ({:.3} s), {}, {}: recorded {}, replayed {} ({} fields differ)\n",
                    d.cycle, d.t_s, d.service, d.field, d.recorded, d.replayed, d.fields_differing
                );
                if let Some(g) = d.after_gap {
                    s += &format!(
                        "  after the recording's gap at cycles {}..{}: the stages stepped on cycles the \
                         replay does not have\n",
                        g.from_cycle,
                        g.from_cycle + g.cycles - 1
                    );
                }
                if let Some(r) = d.after_restart {
                    s += &format!(
                        "  after {}'s restart at cycle {}: what the restarted process took over from its \
                         predecessor is not replayed, so this is where the restart broke determinism\n",
                        r.process, r.cycle
                    );
                }
                s += &format!("{} cycles diverge\n", self.divergent_cycles);
            }
        }
        s
    }
}
