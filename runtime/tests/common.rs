//! Helpers shared by the integration tests (included with `mod common;`).
#![allow(dead_code)]

use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

static N: AtomicU32 = AtomicU32::new(0);

/// A prefix no other test (or run) uses.
pub fn unique_prefix() -> String {
    format!(
        "swtest_{}_{}_",
        std::process::id(),
        N.fetch_add(1, Ordering::SeqCst)
    )
}

/// Removes what the run of its prefix left when the test panicked before
/// its [`clean_up`] (which asserts that nothing is left): a failing test
/// leaves nothing in /dev/shm either.
pub struct Leftovers(pub String);

impl Drop for Leftovers {
    fn drop(&mut self) {
        if std::thread::panicking() {
            let _ = runtime::ipc::remove_run_leftovers(&self.0);
        }
    }
}

/// Entries of /dev/shm and /tmp/iceoryx2 whose name contains `prefix`.
///
/// Panics when /dev/shm cannot be read (a check of "nothing left" that
/// cannot look must not pass), or when a /tmp/iceoryx2 directory exists but
/// cannot be read; a /tmp/iceoryx2 directory that does not exist holds
/// nothing.
pub fn leftovers(prefix: &str) -> Vec<String> {
    let mut found = Vec::new();
    for dir in [
        "/dev/shm",
        "/tmp/iceoryx2",
        "/tmp/iceoryx2/nodes",
        "/tmp/iceoryx2/services",
    ] {
        let rd = match std::fs::read_dir(dir) {
            Ok(rd) => rd,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound && dir != "/dev/shm" => continue,
            Err(e) => panic!("cannot read {dir} to look for leftovers of {prefix}: {e}"),
        };
        for e in rd {
            let e = e.unwrap_or_else(|e| panic!("cannot read an entry of {dir}: {e}"));
            let name = e.file_name().to_string_lossy().to_string();
            if name.contains(prefix) {
                found.push(format!("{dir}/{name}"));
            }
        }
    }
    found
}

/// Runs `f` in a thread and fails the test if it does not finish in `limit`.
/// Removes everything the run of `prefix` left and asserts that nothing
/// remains in /dev/shm or iceoryx2's root.
pub fn clean_up(prefix: &str) {
    runtime::ipc::remove_run_leftovers(prefix).expect("cleanup");
    let left = leftovers(prefix);
    assert!(left.is_empty(), "left behind: {left:?}");
}

pub fn with_timeout<T: Send + 'static>(
    limit: Duration,
    f: impl FnOnce() -> T + Send + 'static,
) -> T {
    let (tx, rx) = std::sync::mpsc::channel();
    let handle = std::thread::spawn(move || {
        let _ = tx.send(f());
    });
    match rx.recv_timeout(limit) {
        Ok(v) => {
            let _ = handle.join();
            v
        }
        Err(_) => panic!("test did not finish within {limit:?}"),
    }
}

/// User and system CPU time of this process so far, in clock ticks
/// (fields 14 and 15 of /proc/self/stat).
pub fn cpu_ticks() -> (u64, u64) {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    // The command name (field 2) may contain spaces; fields after ')' are safe.
    let after = stat.rsplit_once(')').map(|(_, r)| r).unwrap_or("");
    let f: Vec<&str> = after.split_whitespace().collect();
    // after ')' the first field is field 3 (state): utime is field 14 → index 11.
    let utime = f.get(11).and_then(|v| v.parse().ok()).unwrap_or(0);
    let stime = f.get(12).and_then(|v| v.parse().ok()).unwrap_or(0);
    (utime, stime)
}

/// CPU time the calling thread has run so far, in ns
/// (first field of /proc/thread-self/schedstat).
pub fn thread_cpu_ns() -> u64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next().and_then(|v| v.parse().ok()))
        .unwrap_or(0)
}
