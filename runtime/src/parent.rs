//! Children die with their supervisor.
//!
//! `stillwater run` starts every process as its child. Should the supervisor
//! die (SIGKILL, a crash), its children must not run on holding the winches
//! and the shared memory: [`die_with_parent`] asks the kernel to SIGKILL
//! this process when its parent dies (`prctl(PR_SET_PDEATHSIG, SIGKILL)`,
//! through `nix`'s safe wrapper, so no `unsafe` of our own).
//!
//! Two details:
//! - The death signal fires when the parent *thread* that forked the child
//!   exits; the supervisor therefore spawns its children from its main
//!   thread.
//! - A parent that died before the call cannot be caught by it. The
//!   supervisor passes its pid in [`SUPERVISOR_PID_ENV`]; if this process's
//!   parent is no longer that pid, [`die_with_parent`] reports
//!   [`ParentError::Orphaned`] and the caller exits.

/// The environment variable in which the supervisor passes its pid.
pub const SUPERVISOR_PID_ENV: &str = "STILLWATER_SUPERVISOR_PID";

/// Why [`die_with_parent`] did not arm.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ParentError {
    /// The kernel refused `PR_SET_PDEATHSIG`.
    #[error("prctl(PR_SET_PDEATHSIG, SIGKILL) failed: {0}")]
    Prctl(String),
    /// The supervisor named in [`SUPERVISOR_PID_ENV`] is not our parent
    /// any more: it died before the death signal was armed.
    #[error("the supervisor (pid {expected}) is gone: parent is now pid {actual}")]
    Orphaned {
        /// The supervisor's pid from the environment.
        expected: u32,
        /// The present parent pid.
        actual: u32,
    },
}

/// Arms SIGKILL on the death of the parent (call first thing in `main`).
///
/// Returns [`ParentError::Orphaned`] if `$STILLWATER_SUPERVISOR_PID` is set
/// and is not the parent any more (the caller should exit at once). Without
/// that variable (a process started by hand) the death signal is armed all
/// the same: the shell is the parent then.
pub fn die_with_parent() -> Result<(), ParentError> {
    die_with_parent_signal(nix::sys::signal::Signal::SIGKILL)
}

/// As [`die_with_parent`], with `signal` as the death signal. sim-hardware
/// asks for SIGTERM: it then brakes its drives and records that before it
/// exits (the winch drives' safe state; a stage just dies with SIGKILL).
pub fn die_with_parent_signal(signal: nix::sys::signal::Signal) -> Result<(), ParentError> {
    nix::sys::prctl::set_pdeathsig(signal).map_err(|e| ParentError::Prctl(e.to_string()))?;
    if let Some(expected) = std::env::var(SUPERVISOR_PID_ENV)
        .ok()
        .and_then(|s| s.trim().parse::<u32>().ok())
    {
        let actual = std::os::unix::process::parent_id();
        if actual != expected {
            return Err(ParentError::Orphaned { expected, actual });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nix::sys::prctl::{get_pdeathsig, set_pdeathsig};
    use nix::sys::signal::Signal;

    /// What `die_with_parent` must answer in this process: `Ok` without the
    /// supervisor's variable or with our parent's pid in it, `Orphaned`
    /// otherwise (the variable is process-wide: it is read, never set, here;
    /// tests run in parallel).
    fn expected() -> Result<(), ParentError> {
        let actual = std::os::unix::process::parent_id();
        match std::env::var(SUPERVISOR_PID_ENV)
            .ok()
            .and_then(|s| s.trim().parse::<u32>().ok())
        {
            Some(expected) if expected != actual => Err(ParentError::Orphaned { expected, actual }),
            _ => Ok(()),
        }
    }

    /// The death signal is armed, as the kernel reads it back
    /// (`prctl(PR_GET_PDEATHSIG)`): SIGKILL by default, the signal asked for
    /// otherwise. The death signal belongs to the calling thread: the test
    /// runs on a thread of its own (which starts without one), so the
    /// harness's threads keep theirs.
    #[test]
    fn arms_in_a_test_process() {
        std::thread::spawn(|| {
            assert_eq!(get_pdeathsig(), Ok(None), "a new thread starts unarmed");
            assert_eq!(die_with_parent(), expected());
            assert_eq!(get_pdeathsig(), Ok(Some(Signal::SIGKILL)));
            assert_eq!(die_with_parent_signal(Signal::SIGTERM), expected());
            assert_eq!(get_pdeathsig(), Ok(Some(Signal::SIGTERM)));
            set_pdeathsig(None).unwrap();
            assert_eq!(get_pdeathsig(), Ok(None));
        })
        .join()
        .expect("the test thread");
    }
}
