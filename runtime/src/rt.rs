//! Real-time setup: SCHED_FIFO priority, CPU affinity, mlockall, stack
//! pre-faulting and keeping the process's CPUs out of the idle halt, each
//! applied as asked where the OS allows and reported as it actually took
//! effect.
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

mod keep_awake;
pub use keep_awake::keep_awake;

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
    /// Keep every CPU of `cpus` from halting when it goes idle: one
    /// SCHED_IDLE thread per CPU spins there whenever nothing else runs
    /// ([`keep_awake`]).
    #[serde(default)]
    pub keep_awake: bool,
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
    /// The CPUs a keep-awake thread spins on ([`RtSettings::keep_awake`]).
    #[serde(default)]
    pub keep_awake: Vec<usize>,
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
        let cpus_ok = settings.cpus.is_empty() || cpu_set(&settings.cpus) == self.cpus;
        let awake_ok = !settings.keep_awake
            || (!settings.cpus.is_empty() && cpu_set(&settings.cpus) == self.keep_awake);
        prio_ok && cpus_ok && (!settings.mlockall || self.mlockall) && awake_ok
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

    let mut awake = Vec::new();
    if settings.keep_awake {
        let on = cpu_set(&settings.cpus);
        if on.is_empty() {
            warn(
                &mut warnings,
                "keep_awake needs the process's cpus; none are set".to_string(),
            );
        }
        for cpu in on {
            match keep_awake(cpu) {
                Ok(()) => awake.push(cpu),
                Err(e) => warn(
                    &mut warnings,
                    format!("keep-awake on CPU {cpu} refused: {e}"),
                ),
            }
        }
    }

    let report = RtReport {
        policy,
        priority,
        cpus,
        mlockall: locked,
        keep_awake: awake,
        warnings,
    };
    tracing::info!(
        policy = %report.policy,
        priority = report.priority,
        cpus = ?report.cpus,
        mlockall = report.mlockall,
        keep_awake = ?report.keep_awake,
        "real-time settings in effect"
    );
    report
}

/// `cpus` sorted, each once.
fn cpu_set(cpus: &[usize]) -> Vec<usize> {
    let mut v = cpus.to_vec();
    v.sort_unstable();
    v.dedup();
    v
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
        keep_awake: s.keep_awake,
    }
}

/// The number of CPUs configured on this machine (the CPUs that
/// `[processes.NAME] cpus` may name).
pub use shared_types::topology::cpu_count;

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::{Arc, Mutex};

    /// The calling thread as the kernel sees it: policy, static priority,
    /// the CPUs it may run on.
    #[derive(Debug, Clone, PartialEq, Eq)]
    struct Kernel {
        policy: i32,
        priority: i32,
        cpus: Vec<usize>,
    }

    #[allow(unsafe_code)]
    fn kernel() -> Kernel {
        // SAFETY: pid 0 is the calling thread; sched_getscheduler takes no
        // memory; sched_getparam writes one sched_param into a valid,
        // zero-initialised value; sched_getaffinity writes at most
        // size_of::<cpu_set_t>() bytes into a valid, zeroed cpu_set_t, and
        // CPU_ISSET reads one bit of it below CPU_SETSIZE.
        unsafe {
            let policy = libc::sched_getscheduler(0);
            assert!(
                policy >= 0,
                "sched_getscheduler: {}",
                std::io::Error::last_os_error()
            );
            let mut param: libc::sched_param = core::mem::zeroed();
            assert_eq!(libc::sched_getparam(0, &mut param), 0, "sched_getparam");
            let mut set: libc::cpu_set_t = core::mem::zeroed();
            assert_eq!(
                libc::sched_getaffinity(0, core::mem::size_of::<libc::cpu_set_t>(), &mut set),
                0,
                "sched_getaffinity"
            );
            let cpus = (0..libc::CPU_SETSIZE as usize)
                .filter(|&c| libc::CPU_ISSET(c, &set))
                .collect();
            Kernel {
                policy,
                priority: param.sched_priority,
                cpus,
            }
        }
    }

    fn policy_name(p: i32) -> &'static str {
        match p {
            libc::SCHED_FIFO => "SCHED_FIFO",
            libc::SCHED_RR => "SCHED_RR",
            libc::SCHED_OTHER => "SCHED_OTHER",
            libc::SCHED_BATCH => "SCHED_BATCH",
            libc::SCHED_IDLE => "SCHED_IDLE",
            _ => "unknown",
        }
    }

    /// Whether this thread may set SCHED_FIFO `priority`: CAP_SYS_NICE in
    /// its effective set, or an RLIMIT_RTPRIO that allows it.
    fn may_set_fifo(priority: u8) -> bool {
        let status = std::fs::read_to_string("/proc/thread-self/status").expect("status");
        let cap_eff = status
            .lines()
            .find_map(|l| l.strip_prefix("CapEff:"))
            .and_then(|v| u64::from_str_radix(v.trim(), 16).ok())
            .expect("CapEff");
        const CAP_SYS_NICE: u32 = 23;
        cap_eff & (1 << CAP_SYS_NICE) != 0 || rtprio_limit() >= u64::from(priority)
    }

    #[allow(unsafe_code)]
    fn rtprio_limit() -> u64 {
        let mut lim = libc::rlimit {
            rlim_cur: 0,
            rlim_max: 0,
        };
        // SAFETY: getrlimit writes one rlimit into a valid value.
        assert_eq!(unsafe { libc::getrlimit(libc::RLIMIT_RTPRIO, &mut lim) }, 0);
        lim.rlim_cur
    }

    /// Drops CAP_SYS_NICE from the effective set of the calling thread only
    /// (capabilities are per thread; the permitted set keeps it, and the
    /// thread ends with the test).
    #[allow(unsafe_code)]
    fn drop_cap_sys_nice_in_this_thread() {
        #[repr(C)]
        struct Header {
            version: u32,
            pid: i32,
        }
        #[repr(C)]
        #[derive(Clone, Copy)]
        struct Data {
            effective: u32,
            permitted: u32,
            inheritable: u32,
        }
        const VERSION_3: u32 = 0x2008_0522;
        let mut h = Header {
            version: VERSION_3,
            pid: 0,
        };
        let mut d = [Data {
            effective: 0,
            permitted: 0,
            inheritable: 0,
        }; 2];
        // SAFETY: capget/capset (version 3) read a header and write/read two
        // data structs, all valid #[repr(C)] values of the kernel's layout;
        // pid 0 is the calling thread, and only its capabilities change.
        unsafe {
            assert_eq!(
                libc::syscall(libc::SYS_capget, &mut h, d.as_mut_ptr()),
                0,
                "capget"
            );
            d[0].effective &= !(1 << 23);
            h.pid = 0;
            assert_eq!(libc::syscall(libc::SYS_capset, &h, d.as_ptr()), 0, "capset");
        }
    }

    /// What `apply` logs, captured on the calling thread.
    #[derive(Clone, Default)]
    struct Log(Arc<Mutex<Vec<u8>>>);

    impl std::io::Write for Log {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            self.0.lock().unwrap().extend_from_slice(buf);
            Ok(buf.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    /// `apply` on a fresh thread (the test harness's threads keep their
    /// scheduling), after `prepare` there: the report, the kernel's view
    /// before and after, and the log.
    fn apply_in_thread(settings: RtSettings, prepare: fn()) -> (RtReport, Kernel, Kernel, String) {
        let log = Log::default();
        let writer = log.clone();
        let (report, before, after) = std::thread::spawn(move || {
            prepare();
            let subscriber = tracing_subscriber::fmt()
                .with_writer(move || writer.clone())
                .with_ansi(false)
                .finish();
            let before = kernel();
            let report = tracing::subscriber::with_default(subscriber, || apply(&settings));
            (report, before, kernel())
        })
        .join()
        .expect("rt thread");
        let text = String::from_utf8(log.0.lock().unwrap().clone()).expect("utf-8 log");
        println!("{}", serde_json::to_string(&report).expect("json"));
        (report, before, after, text)
    }

    /// The report says what the kernel says, whatever took effect.
    fn assert_report_is_the_kernel(report: &RtReport, k: &Kernel) {
        assert_eq!(report.policy, policy_name(k.policy), "{report:?} vs {k:?}");
        assert_eq!(report.priority, k.priority, "{report:?} vs {k:?}");
        assert_eq!(report.cpus, k.cpus, "{report:?} vs {k:?}");
    }

    /// Each refusal is in the report and in one loud warning in the log.
    fn assert_warned(report: &RtReport, log: &str, what: &str) {
        assert!(
            report.warnings.iter().any(|w| w.contains(what)),
            "no warning about {what:?}: {report:?}"
        );
        assert!(
            log.lines().any(|l| l.contains("WARN")
                && l.contains("REAL-TIME SETTING NOT APPLIED")
                && l.contains(what)),
            "no loud warning about {what:?} in the log:\n{log}"
        );
    }

    /// SCHED_FIFO 10 on CPU 0: where the thread may have them (root here)
    /// the kernel runs it so and the report says so without a warning;
    /// where it may not, the kernel keeps the old setting and the report
    /// and the log say it was refused.
    #[test]
    fn report_is_consistent_with_request() {
        let settings = RtSettings {
            priority: Some(10),
            cpus: vec![0],
            mlockall: false,
            keep_awake: false,
            prefault_stack_kib: 64,
        };
        let (report, before, after, log) = apply_in_thread(settings.clone(), || {});
        assert_report_is_the_kernel(&report, &after);
        if may_set_fifo(10) {
            assert_eq!((after.policy, after.priority), (libc::SCHED_FIFO, 10));
            assert!(
                !report.warnings.iter().any(|w| w.contains("SCHED_FIFO")),
                "{report:?}"
            );
        } else {
            assert_eq!(
                (after.policy, after.priority),
                (before.policy, before.priority)
            );
            assert_warned(&report, &log, "SCHED_FIFO priority 10 refused");
        }
        if before.cpus.contains(&0) {
            assert_eq!(after.cpus, vec![0]);
        } else {
            assert_eq!(after.cpus, before.cpus);
            assert_warned(&report, &log, "CPU affinity [0] refused");
        }
        assert_eq!(report.satisfies(&settings), report.warnings.is_empty());
        assert_eq!(report.warnings.is_empty(), !log.contains("WARN"), "{log}");
    }

    /// A thread without CAP_SYS_NICE (and RLIMIT_RTPRIO below the asked
    /// priority) is refused SCHED_FIFO by the kernel, and a CPU that does not
    /// exist is refused: the thread runs on as it was, and the report and a
    /// loud warning per setting say what was refused.
    #[test]
    fn refused_settings_are_reported_and_warned() {
        // RLIMIT_RTPRIO is 0 here; where it allows every priority, no
        // SCHED_FIFO refusal can be provoked (the CPU's refusal still is)
        let limit = rtprio_limit();
        let priority = (limit < 99).then(|| (limit + 1) as u8);
        if priority.is_none() {
            println!(
                "RLIMIT_RTPRIO {limit} allows every priority: SCHED_FIFO refusal not provoked"
            );
        }
        let missing_cpu = cpu_count() + 7;
        let settings = RtSettings {
            priority,
            cpus: vec![missing_cpu],
            mlockall: false,
            keep_awake: false,
            prefault_stack_kib: 0,
        };
        let (report, before, after, log) =
            apply_in_thread(settings.clone(), drop_cap_sys_nice_in_this_thread);
        assert_report_is_the_kernel(&report, &after);
        assert_eq!(after, before, "refused settings changed the thread");
        assert_eq!(report.policy, "SCHED_OTHER");
        assert_warned(
            &report,
            &log,
            &format!("CPU affinity [{missing_cpu}] refused"),
        );
        if let Some(p) = priority {
            assert_warned(&report, &log, &format!("SCHED_FIFO priority {p} refused"));
        }
        assert_eq!(
            report.warnings.len(),
            1 + usize::from(priority.is_some()),
            "{report:?}"
        );
        assert!(!report.satisfies(&settings));
    }

    /// SCHED_OTHER on two CPUs: the kernel runs the thread on exactly those.
    #[test]
    fn sched_other_and_multi_cpu() {
        let allowed = kernel().cpus;
        let cpus: Vec<usize> = allowed.iter().copied().take(2).collect();
        let settings = RtSettings {
            priority: None,
            cpus: cpus.clone(),
            mlockall: false,
            keep_awake: false,
            prefault_stack_kib: 0,
        };
        let (report, _, after, log) = apply_in_thread(settings.clone(), || {});
        assert_report_is_the_kernel(&report, &after);
        assert_eq!((after.policy, after.priority), (libc::SCHED_OTHER, 0));
        assert_eq!(after.cpus, cpus);
        assert!(
            report.warnings.is_empty() && !log.contains("WARN"),
            "{report:?}\n{log}"
        );
        assert!(report.satisfies(&settings), "{report:?}");
    }

    /// A priority outside 1..=99 is refused before the kernel is asked:
    /// a warning, SCHED_OTHER as before.
    #[test]
    fn bad_priority_is_a_warning_not_a_failure() {
        let settings = RtSettings {
            priority: Some(0),
            ..Default::default()
        };
        let (report, before, after, log) = apply_in_thread(settings, || {});
        assert_report_is_the_kernel(&report, &after);
        assert_eq!(after, before);
        assert_eq!(report.policy, "SCHED_OTHER");
        assert_eq!(report.warnings.len(), 1, "{report:?}");
        assert_warned(&report, &log, "priority must be in 1..=99, got 0");
    }
}
