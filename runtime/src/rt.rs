//! Real-time setup: SCHED_FIFO priority, CPU affinity, mlockall and stack
//! pre-faulting, each applied as asked where the OS allows and reported as
//! it actually took effect.
//!
//! Call [`apply`] at the start of `main`, before any thread is spawned:
//! scheduling policy and affinity are per thread (threads spawned later
//! inherit them), memory locking is per process.
//!
//! # Why libc, and where `unsafe` is
//!
//! Priority and policy go through the `thread-priority` crate (set and read
//! back with `pthread_getschedparam`), a single-CPU affinity through
//! `core_affinity`, and the affinity read-back through `core_affinity`'s
//! `sched_getaffinity`. Two things none of them cover need libc: `mlockall`
//! with `MCL_CURRENT | MCL_FUTURE`, and an affinity *set* of more than one
//! CPU (`core_affinity` pins to one core only). Each is one small function
//! below with its `// SAFETY:` argument; `nix` would wrap both but would be
//! a new dependency for two calls.

use serde::{Deserialize, Serialize};
use thread_priority::{
    RealtimeThreadSchedulePolicy, ThreadPriority, ThreadPriorityValue, ThreadSchedulePolicy,
};

/// What real-time settings a process asks for (from the launch file).
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct RtSettings {
    /// SCHED_FIFO priority 1..=99; `None` keeps SCHED_OTHER.
    pub priority: Option<u8>,
    /// CPUs to run on; empty keeps the inherited affinity.
    pub cpus: Vec<usize>,
    /// Lock all current and future memory (`mlockall(MCL_CURRENT|MCL_FUTURE)`).
    pub mlockall: bool,
    /// KiB of stack to touch now so the loop never page-faults on it (0: none).
    pub prefault_stack_kib: usize,
}

/// What actually took effect, read back from the OS after [`apply`].
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct RtReport {
    /// The scheduling policy of the calling thread: "SCHED_FIFO",
    /// "SCHED_OTHER", "SCHED_RR", ... or "unknown".
    pub policy: String,
    /// The static priority of the calling thread (0 under SCHED_OTHER).
    pub priority: i32,
    /// The CPUs the calling thread may run on.
    pub cpus: Vec<usize>,
    /// Whether `mlockall` succeeded.
    pub mlockall: bool,
    /// One line per setting the OS refused or that could not be read back.
    pub warnings: Vec<String>,
}

impl RtReport {
    /// True if everything asked for in `settings` took effect.
    pub fn satisfies(&self, settings: &RtSettings) -> bool {
        let prio_ok = match settings.priority {
            Some(p) => self.policy == "SCHED_FIFO" && self.priority == i32::from(p),
            None => true,
        };
        let cpus_ok = settings.cpus.is_empty() || {
            let mut want = settings.cpus.clone();
            want.sort_unstable();
            want.dedup();
            want == self.cpus
        };
        prio_ok && cpus_ok && (!settings.mlockall || self.mlockall)
    }
}

/// Applies `settings` to the calling thread and process. Never fails: where
/// the OS refuses a setting (not root, no CAP_SYS_NICE, RLIMIT_MEMLOCK, a CPU
/// that does not exist), it logs one loud `warn!` for that setting, records
/// it in [`RtReport::warnings`] and goes on.
pub fn apply(settings: &RtSettings) -> RtReport {
    let mut warnings = Vec::new();

    // Memory first: locking after the other settings would also lock what
    // they allocate, but locking first makes the stack pre-fault stick.
    let mut locked = false;
    if settings.mlockall {
        match lock_all_memory() {
            Ok(()) => locked = true,
            Err(e) => warn(
                &mut warnings,
                format!("mlockall(MCL_CURRENT|MCL_FUTURE) refused: {e}"),
            ),
        }
    }
    if settings.prefault_stack_kib > 0 {
        prefault_stack(settings.prefault_stack_kib);
    }

    if !settings.cpus.is_empty() {
        if let Err(e) = set_affinity(&settings.cpus) {
            warn(
                &mut warnings,
                format!("CPU affinity {:?} refused: {e}", settings.cpus),
            );
        }
    }

    if let Some(p) = settings.priority {
        if let Err(e) = set_fifo(p) {
            warn(
                &mut warnings,
                format!("SCHED_FIFO priority {p} refused: {e}"),
            );
        }
    }

    let (policy, priority) = match read_policy() {
        Ok(v) => v,
        Err(e) => {
            warn(
                &mut warnings,
                format!("cannot read back the scheduling policy: {e}"),
            );
            ("unknown".to_string(), 0)
        }
    };
    let cpus = match core_affinity::get_core_ids() {
        Some(ids) => ids.into_iter().map(|c| c.id).collect(),
        None => {
            warn(
                &mut warnings,
                "cannot read back the CPU affinity".to_string(),
            );
            Vec::new()
        }
    };

    let report = RtReport {
        policy,
        priority,
        cpus,
        mlockall: locked,
        warnings,
    };
    tracing::info!(
        policy = %report.policy,
        priority = report.priority,
        cpus = ?report.cpus,
        mlockall = report.mlockall,
        "real-time settings in effect"
    );
    report
}

fn warn(warnings: &mut Vec<String>, msg: String) {
    tracing::warn!("REAL-TIME SETTING NOT APPLIED: {msg}; running on without it");
    warnings.push(msg);
}

fn set_fifo(priority: u8) -> Result<(), String> {
    if !(1..=99).contains(&priority) {
        return Err(format!("priority must be in 1..=99, got {priority}"));
    }
    let value = ThreadPriorityValue::try_from(priority).map_err(|e| e.to_string())?;
    thread_priority::set_thread_priority_and_policy(
        thread_priority::thread_native_id(),
        ThreadPriority::Crossplatform(value),
        ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
    )
    .map_err(|e| format!("{e:?}"))
}

fn read_policy() -> Result<(String, i32), String> {
    let (policy, params) =
        thread_priority::thread_schedule_policy_param(thread_priority::thread_native_id())
            .map_err(|e| format!("{e:?}"))?;
    let name = match policy {
        ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo) => "SCHED_FIFO",
        ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::RoundRobin) => "SCHED_RR",
        ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Deadline) => "SCHED_DEADLINE",
        ThreadSchedulePolicy::Normal(thread_priority::NormalThreadSchedulePolicy::Other) => {
            "SCHED_OTHER"
        }
        ThreadSchedulePolicy::Normal(thread_priority::NormalThreadSchedulePolicy::Batch) => {
            "SCHED_BATCH"
        }
        ThreadSchedulePolicy::Normal(thread_priority::NormalThreadSchedulePolicy::Idle) => {
            "SCHED_IDLE"
        }
    };
    Ok((name.to_string(), params.sched_priority))
}

fn set_affinity(cpus: &[usize]) -> Result<(), String> {
    let max = 8 * core::mem::size_of::<libc::cpu_set_t>();
    if let Some(bad) = cpus.iter().find(|&&c| c >= max) {
        return Err(format!("CPU {bad} beyond the cpu_set_t range"));
    }
    if let [one] = cpus {
        if core_affinity::set_for_current(core_affinity::CoreId { id: *one }) {
            return Ok(());
        }
        return Err(format!(
            "sched_setaffinity({one}): {}",
            std::io::Error::last_os_error()
        ));
    }
    set_affinity_mask(cpus)
}

/// `sched_setaffinity` of the calling thread to a set of CPUs (all below
/// `CPU_SETSIZE`, checked by the caller).
#[allow(unsafe_code)]
fn set_affinity_mask(cpus: &[usize]) -> Result<(), String> {
    // SAFETY: cpu_set_t is a plain bit array for which all-zero is the empty
    // set; CPU_SET writes one bit of it for an index below CPU_SETSIZE
    // (checked by the caller); sched_setaffinity reads exactly
    // size_of::<cpu_set_t>() bytes from a valid reference. No memory is
    // retained by the kernel after the call.
    let rc = unsafe {
        let mut set: libc::cpu_set_t = core::mem::zeroed();
        for &c in cpus {
            libc::CPU_SET(c, &mut set);
        }
        libc::sched_setaffinity(0, core::mem::size_of::<libc::cpu_set_t>(), &set)
    };
    if rc == 0 {
        Ok(())
    } else {
        Err(format!(
            "sched_setaffinity({cpus:?}): {}",
            std::io::Error::last_os_error()
        ))
    }
}

/// `mlockall(MCL_CURRENT | MCL_FUTURE)`.
#[allow(unsafe_code)]
fn lock_all_memory() -> Result<(), std::io::Error> {
    // SAFETY: mlockall takes only flags, touches no memory of ours and has no
    // preconditions; its only effect is on the process's page residency.
    let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// Touches `kib` KiB of stack below the caller, 4 KiB per frame, so those
/// pages are resident (and, after mlockall, locked) before the loop runs.
pub fn prefault_stack(kib: usize) {
    #[inline(never)]
    fn touch(frames_left: usize) -> u8 {
        let mut page = [0u8; 4096];
        // black_box keeps the writes (and the frame) from being optimised away.
        std::hint::black_box(&mut page);
        let below = if frames_left > 1 {
            touch(frames_left - 1)
        } else {
            0
        };
        page[frames_left % 4096].wrapping_add(below)
    }
    std::hint::black_box(touch(kib.div_ceil(4)));
}

/// What the RT setup is asked for by a process's `[processes.NAME]`
/// settings.
pub fn settings_of(s: &shared_types::topology::ProcessSettings) -> RtSettings {
    RtSettings {
        priority: s.realtime.then_some(s.priority),
        cpus: s.cpus.clone(),
        mlockall: s.mlockall,
        prefault_stack_kib: 256,
    }
}

/// The number of CPUs configured on this machine (the CPUs that
/// `[processes.NAME] cpus` may name).
pub use shared_types::topology::cpu_count;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn report_is_consistent_with_request() {
        // Run in a thread of its own so the test harness's other threads keep
        // their scheduling.
        let handle = std::thread::spawn(|| {
            let settings = RtSettings {
                priority: Some(10),
                cpus: vec![0],
                mlockall: false,
                prefault_stack_kib: 64,
            };
            let report = apply(&settings);
            (settings, report)
        });
        let (settings, report) = handle.join().expect("rt thread");
        println!("{}", serde_json::to_string(&report).expect("json"));
        if report.policy == "SCHED_FIFO" {
            assert_eq!(report.priority, 10);
        } else {
            assert!(
                !report.warnings.is_empty(),
                "refused setting without a warning"
            );
        }
        if report.cpus != vec![0] {
            assert!(report.warnings.iter().any(|w| w.contains("affinity")));
        }
        assert_eq!(report.satisfies(&settings), report.warnings.is_empty());
    }

    #[test]
    fn sched_other_and_multi_cpu() {
        let handle = std::thread::spawn(|| {
            let n = core_affinity::get_core_ids().map(|v| v.len()).unwrap_or(1);
            let cpus: Vec<usize> = (0..n.min(2)).collect();
            let settings = RtSettings {
                priority: None,
                cpus,
                mlockall: false,
                prefault_stack_kib: 0,
            };
            (settings.clone(), apply(&settings))
        });
        let (settings, report) = handle.join().expect("rt thread");
        assert_eq!(report.policy, "SCHED_OTHER");
        assert_eq!(report.priority, 0);
        assert!(report.satisfies(&settings), "{report:?}");
    }

    #[test]
    fn bad_priority_is_a_warning_not_a_failure() {
        let report = std::thread::spawn(|| {
            apply(&RtSettings {
                priority: Some(0),
                ..Default::default()
            })
        })
        .join()
        .expect("rt thread");
        assert_eq!(report.warnings.len(), 1);
        assert_eq!(report.policy, "SCHED_OTHER");
    }
}
