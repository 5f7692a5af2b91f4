//! The simulated hardware behind the hardware seam: [`SimHardware`] as a
//! [`Hardware`], for the tick loop of its process and for the lockstep
//! simulator.
//!
//! The simulation's time is the scenario time of the seam: a read at the
//! tick of cycle `k` first integrates the plant to `k · PERIOD_NS`, a write
//! integrates it to the command's arrival, `hold_until` integrates on with
//! the drives holding their set-points. The truth of a read stays that of
//! its instant however far the plant moved since (it is taken before the
//! plant first changes).

use shared_types::hardware::{Arrival, Hardware, Refusal, ResumeError, Tick};
use shared_types::{Header, HeadingSample, PlantSnapshot, RawHw, Truth, WinchCmd, PERIOD_NS};

use crate::{PlantState, SimHardware};

impl Hardware for SimHardware {
    fn read(&mut self, tick: Tick) -> RawHw {
        self.advance_to(tick.cycle * PERIOD_NS);
        let raw = self.sample_raw(tick.now_ns);
        self.truth_is_present();
        raw
    }

    fn truth(&mut self, header: Header) -> Option<Truth> {
        Some(self.truth_of_read(header))
    }

    fn heading(&mut self) -> Option<HeadingSample> {
        self.heading_sample()
    }

    fn check(&mut self, cmd: &WinchCmd, at: Arrival) -> Result<(), Refusal> {
        self.check_command(cmd, at.now_ns, at.chain)
    }

    fn apply(&mut self, cmd: &WinchCmd, at: Arrival) {
        self.keep_truth_of_read();
        self.advance_to(at.t_ns);
        self.apply_checked(cmd);
    }

    fn write(&mut self, cmd: &WinchCmd, at: Arrival) -> Result<(), Refusal> {
        self.keep_truth_of_read();
        self.advance_to(at.t_ns);
        self.apply_from(cmd, at.now_ns, at.chain)
    }

    fn hold_until(&mut self, t_ns: u64) {
        self.keep_truth_of_read();
        self.advance_to(t_ns);
        // the next tick's readings, in the slack (the plant is there now)
        self.read_ahead();
    }

    fn enter_safe_state(&mut self) -> bool {
        self.keep_truth_of_read();
        self.brake_now()
    }

    fn snapshot(&self, cycle: u64, now_ns: u64) -> PlantSnapshot {
        self.snapshot_sample(cycle, now_ns)
    }

    fn resume(&mut self, s: &PlantSnapshot) -> Result<(), ResumeError> {
        if !s.is_finite() {
            return Err(ResumeError::NotFinite);
        }
        self.truth_is_present();
        self.restore(&PlantState {
            t_ns: s.t_ns,
            theta: s.theta,
            omega_p: s.omega_p,
            setpoint: s.setpoint,
            applied: s.applied,
            braked: s.braked != 0,
            hold_len: s.hold_len,
            hold_tension: s.hold_tension,
        });
        Ok(())
    }
}
