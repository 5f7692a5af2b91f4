//! What a stage process serves beside its input and output
//! ([`Sidecar`]), and when ([`BetweenSteps`]).

use shared_types::Header;

/// What a stage process serves beside its one input and output, on ports
/// it polls (no listener: the service's publishers never notify it): the
/// controller's operator channel, the estimator's heading.
///
/// The chain's priorities fall along it, so the next stage runs only once
/// this one blocks: whatever the stage does between its publish and its
/// wait is on the cycle's path. [`Self::between_steps`] therefore runs at
/// the warm-up's wake when there is one, and `before_step` should do its
/// work only when the sample it is given needs it.
pub trait Sidecar<S> {
    /// Before each step, with the header of the sample it steps on (after
    /// its input age is recorded: the time counts as the stage's compute).
    fn before_step(&mut self, _stage: &mut S, _input: &Header, _now_ns: u64) {}
    /// Once between two steps: at the warm-up's wake before the next
    /// sample (off the chain's path), or, where no warm-up wake came since
    /// the last step (no `warm_lead_us`, or a sample too late for one),
    /// right before the next step (on it, counted as compute). What it
    /// takes in is in force from the next step on either way.
    fn between_steps(&mut self, _stage: &mut S, _now_ns: u64) {}
    /// On the 10 Hz housekeeping tick (also while the input is silent).
    fn on_tick(&mut self, _stage: &mut S, _now_ns: u64) {}
}

impl<S> Sidecar<S> for () {}

/// When a [`Sidecar`]'s `between_steps` runs: once between two steps, at
/// the warm-up's wake if one comes, else right before the next step (and
/// before the first).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BetweenSteps {
    due: bool,
}

impl Default for BetweenSteps {
    fn default() -> Self {
        BetweenSteps { due: true }
    }
}

impl BetweenSteps {
    /// At a warm-up's wake, or right before a step: whether
    /// `between_steps` runs now (a step came since it last ran).
    pub fn take(&mut self) -> bool {
        std::mem::take(&mut self.due)
    }

    /// A step ran.
    pub fn stepped(&mut self) {
        self.due = true;
    }
}

#[cfg(test)]
mod tests {
    use super::BetweenSteps;

    #[test]
    fn the_sidecar_runs_once_between_steps_at_the_warm_up_if_one_comes() {
        let mut b = BetweenSteps::default();
        // before the first step
        assert!(b.take());
        b.stepped();
        // a warm-up's wake takes it, off the path; the step after it
        // does not run it again, nor a second wake
        assert!(b.take());
        assert!(!b.take());
        assert!(!b.take());
        b.stepped();
        // no warm-up's wake came (none configured, or a late sample):
        // right before the next step, once
        assert!(b.take());
        assert!(!b.take());
        // no step since: a warm-up's wake has nothing to take
        assert!(!b.take());
        b.stepped();
        assert!(b.take());
    }
}
