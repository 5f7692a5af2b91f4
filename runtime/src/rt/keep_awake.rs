//! The keep-awake thread of [`super::RtSettings::keep_awake`]: a CPU that
//! never halts when it goes idle.

use thread_priority::{NormalThreadSchedulePolicy, ThreadPriority, ThreadSchedulePolicy};

use super::set_affinity;

/// Starts a thread that keeps `cpu` from halting when it goes idle: pinned
/// to it under SCHED_IDLE, it spins (`spin_loop`, no memory, no system
/// call) whenever nothing else wants the CPU, and any other thread there
/// pre-empts it at once. On a virtual CPU an idle halt hands the core back
/// to the host, which runs other work on it: the next wake-up takes longer
/// and finds the caches of the chain gone (`docs/BENCHMARKS.md`, "The
/// chain's CPU kept out of the halt"). The price is the whole CPU, busy all
/// the time (`top` shows 100 %); the thread lives as long as the process.
pub fn keep_awake(cpu: usize) -> Result<(), String> {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::Builder::new()
        .name(format!("keep-awake-{cpu}"))
        .stack_size(KEEP_AWAKE_STACK)
        .spawn(move || {
            let set = set_affinity(&[cpu]).and_then(|()| {
                thread_priority::set_thread_priority_and_policy(
                    thread_priority::thread_native_id(),
                    ThreadPriority::Min,
                    ThreadSchedulePolicy::Normal(NormalThreadSchedulePolicy::Idle),
                )
                .map_err(|e| format!("SCHED_IDLE: {e:?}"))
            });
            let spin = set.is_ok();
            let _ = tx.send(set);
            if spin {
                loop {
                    std::hint::spin_loop();
                }
            }
        })
        .map_err(|e| format!("cannot start the thread: {e}"))?;
    rx.recv()
        .map_err(|_| "the thread ended before it was set up".to_string())?
}

/// The keep-awake thread's stack: it calls nothing once it spins.
const KEEP_AWAKE_STACK: usize = 64 * 1024;

#[cfg(test)]
mod tests {
    use crate::rt::{apply, RtSettings};

    /// A keep-awake thread runs on its CPU under SCHED_IDLE, and `apply`
    /// reports it; without CPUs to keep awake it warns.
    #[test]
    fn keep_awake_spins_on_its_cpu_at_the_idle_class() {
        let report = apply(&RtSettings {
            cpus: vec![0],
            keep_awake: true,
            ..RtSettings::default()
        });
        assert_eq!(report.keep_awake, vec![0], "{:?}", report.warnings);
        let tasks = std::fs::read_dir("/proc/self/task").unwrap();
        let tid = tasks
            .filter_map(|t| t.ok())
            .find(|t| {
                std::fs::read_to_string(t.path().join("comm"))
                    .is_ok_and(|c| c.trim() == "keep-awake-0")
            })
            .and_then(|t| t.file_name().to_str()?.parse::<i32>().ok())
            .expect("a thread named keep-awake-0");
        // the policy, field 41 of the thread's stat (after "pid (comm)")
        let stat = std::fs::read_to_string(format!("/proc/self/task/{tid}/stat")).unwrap();
        let after = &stat[stat.rfind(')').unwrap() + 2..];
        let policy: i32 = after.split(' ').nth(41 - 3).unwrap().parse().unwrap();
        assert_eq!(policy, libc::SCHED_IDLE);
        let status = std::fs::read_to_string(format!("/proc/self/task/{tid}/status")).unwrap();
        let allowed = status
            .lines()
            .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
            .unwrap()
            .trim()
            .to_string();
        assert_eq!(allowed, "0");

        let report = apply(&RtSettings {
            keep_awake: true,
            ..RtSettings::default()
        });
        assert!(report.keep_awake.is_empty());
        assert!(
            report.warnings.iter().any(|w| w.contains("keep_awake")),
            "{:?}",
            report.warnings
        );
    }
}
