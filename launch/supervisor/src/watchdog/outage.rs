//! A fault's outage: the gap in the winch commands (either chain's) that
//! follows it, from the commands' stamps as the supervisor drains them.

use launch_report::faults::FaultRecord;

/// A pause between two winch commands this long is an outage.
const OUTAGE_GAP_NS: u64 = 10_000_000;
/// A fault after which the commands flowed this long without such a gap
/// caused no outage.
const NO_OUTAGE_AFTER_NS: u64 = 2_000_000_000;

/// A fault whose outage is still open.
#[derive(Debug, Clone, Copy)]
struct Open {
    fault: usize,
    t_ns: u64,
}

/// The open outages and the newest command stamp.
#[derive(Debug, Default)]
pub struct Outages {
    open: Vec<Open>,
    last_cmd_ns: Option<u64>,
}

impl Outages {
    /// Fault `fault` happened at `t_ns`: its outage is open.
    pub fn open(&mut self, fault: usize, t_ns: u64) {
        self.open.push(Open { fault, t_ns });
    }

    /// A winch command stamped `stamp_ns` (in stamp order): an open outage
    /// it ends after a gap of [`OUTAGE_GAP_NS`] gets `outage_ms` from its
    /// fault to this command; one without a gap for [`NO_OUTAGE_AFTER_NS`]
    /// gets 0.
    pub fn command(&mut self, stamp_ns: u64, faults: &mut [FaultRecord]) {
        let prev = self.last_cmd_ns;
        self.last_cmd_ns = Some(prev.map_or(stamp_ns, |p| p.max(stamp_ns)));
        self.open.retain(|o| {
            if stamp_ns <= o.t_ns {
                return true;
            }
            let ms = |ns: u64| ns as f64 / 1e6;
            let gap = prev.is_some_and(|p| stamp_ns.saturating_sub(p) >= OUTAGE_GAP_NS);
            let Some(f) = faults.get_mut(o.fault) else {
                return false;
            };
            if gap {
                f.outage_ms = Some(ms(stamp_ns - o.t_ns));
                false
            } else if stamp_ns - o.t_ns >= NO_OUTAGE_AFTER_NS {
                f.outage_ms = Some(0.0);
                false
            } else {
                true
            }
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn a_gap_after_the_fault_is_its_outage_and_none_is_zero() {
        let mut faults = vec![FaultRecord::default(), FaultRecord::default()];
        let mut o = Outages::default();
        for k in 0..100 {
            o.command(k * MS, &mut faults);
        }
        // fault 0 at 99.5 ms: the commands stop until 180 ms
        o.open(0, 99 * MS + MS / 2);
        o.command(180 * MS, &mut faults);
        assert_eq!(faults[0].outage_ms, Some(80.5));
        // fault 1 at 200 ms: commands go on every ms for 2 s
        o.open(1, 200 * MS);
        for k in 181..2300 {
            o.command(k * MS, &mut faults);
        }
        assert_eq!(faults[1].outage_ms, Some(0.0));
    }
}
