//! Helpers shared by the integration tests: finding the workspace's
//! binaries, running a command with a timeout, fresh output directories,
//! a stack started in the background, its prefix and what it left.

pub mod fault_trace;
pub mod steady;

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// `stillwater run` of `duration_s` with ideal sensors, the fault plan
/// `faults` and the `--set` overrides `extra`, into a fresh directory
/// named after `tag`; the run's directory and its output.
pub fn run_ideal(tag: &str, duration_s: u32, faults: &[&str], extra: &[&str]) -> (PathBuf, Output) {
    let out = fresh_dir(tag).join("run");
    let mut cmd = Command::new(bin("stillwater"));
    cmd.args([
        "run",
        "--duration",
        &duration_s.to_string(),
        "--set",
        "sensors.ideal=true",
        "--no-plots",
    ]);
    for f in faults {
        cmd.arg("--fault").arg(f);
    }
    for s in extra {
        cmd.arg("--set").arg(s);
    }
    cmd.arg("--out").arg(&out);
    let o = run_with_timeout(&mut cmd, Duration::from_secs(u64::from(duration_s) + 90));
    (out, o)
}

/// The directory of the workspace's binaries of the profile these tests were
/// built with (`target/<profile>/`), or `$STILLWATER_BIN_DIR`.
pub fn bin_dir() -> PathBuf {
    if let Some(d) = std::env::var_os("STILLWATER_BIN_DIR") {
        return PathBuf::from(d);
    }
    let exe = std::env::current_exe().expect("test executable path");
    // target/<profile>/deps/<test> → target/<profile>
    exe.parent()
        .and_then(Path::parent)
        .expect("target/<profile>")
        .to_path_buf()
}

/// The path of binary `name`; panics with the command that builds it.
pub fn bin(name: &str) -> PathBuf {
    let p = bin_dir().join(name);
    assert!(
        p.exists(),
        "{} is missing: build the binaries first (`cargo build --release --workspace --bins`, as the README says)",
        p.display()
    );
    p
}

/// Run `cmd` to completion with a timeout; on timeout the child (and only
/// it, by PID) is killed and the test fails.
pub fn run_with_timeout(cmd: &mut Command, timeout: Duration) -> Output {
    let mut child = cmd
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn");
    let start = Instant::now();
    loop {
        match child.try_wait().expect("wait") {
            Some(_) => return child.wait_with_output().expect("output"),
            None if start.elapsed() > timeout => {
                let _ = child.kill();
                let out = child.wait_with_output().expect("output");
                panic!(
                    "timed out after {timeout:?}: {cmd:?}\nstdout:\n{}\nstderr:\n{}",
                    String::from_utf8_lossy(&out.stdout),
                    String::from_utf8_lossy(&out.stderr)
                );
            }
            None => std::thread::sleep(Duration::from_millis(20)),
        }
    }
}

/// A finished command's exit status, stdout and stderr, for a message.
pub fn describe(o: &Output) -> String {
    format!(
        "exit {:?}\nstdout:\n{}\nstderr:\n{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// A fresh, empty directory under the system temp dir, unique to this test.
/// The directories of earlier runs of the same tag whose test process has
/// ended are removed first, so that what a run leaves for inspection (the
/// last one, failed or not) does not pile up in the temp dir.
pub fn fresh_dir(tag: &str) -> PathBuf {
    remove_ended_runs(tag);
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.subsec_nanos())
        .unwrap_or(0);
    let d = std::env::temp_dir().join(format!(
        "stillwater-test-{tag}-{}-{nanos}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("create test dir");
    d
}

/// A file's JSON; panics with its path.
pub fn json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Polls `f` every 10 ms until it gives a value; panics after `timeout`.
pub fn wait_for<T>(what: &str, timeout: Duration, mut f: impl FnMut() -> Option<T>) -> T {
    let t0 = Instant::now();
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(t0.elapsed() < timeout, "{what}: nothing after {timeout:?}");
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// A child that is killed (by its PID only) and reaped if the test fails
/// before it ended; a `stillwater run` child's shared memory (found by its
/// run directory's `supervisor.json`) is removed then too.
pub struct ChildGuard {
    child: std::process::Child,
    run_dir: Option<PathBuf>,
}

impl ChildGuard {
    /// Guards `child`; `run_dir`: its run directory, if it is a stack.
    pub fn new(child: std::process::Child, run_dir: Option<PathBuf>) -> Self {
        ChildGuard { child, run_dir }
    }

    /// Waits for the child's exit, at most `timeout`.
    pub fn wait_timeout(&mut self, timeout: Duration) -> std::process::ExitStatus {
        wait_for("the child's exit", timeout, || {
            self.child.try_wait().expect("wait")
        })
    }
}

impl Drop for ChildGuard {
    fn drop(&mut self) {
        if self.child.try_wait().ok().flatten().is_none() {
            let _ = self.child.kill();
            let _ = self.child.wait();
            let prefix = self
                .run_dir
                .as_ref()
                .and_then(|d| std::fs::read_to_string(d.join("supervisor.json")).ok())
                .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
                .and_then(|v| v["prefix"].as_str().map(str::to_string));
            if let Some(p) = prefix {
                remove_shm(&p);
            }
        }
    }
}

/// Removes what the processes of iceoryx2 prefix `prefix` left in
/// /dev/shm once they are gone (they die with their supervisor: at most
/// 5 s is waited for them); for a test that failed before its stack ended.
pub fn remove_shm(prefix: &str) {
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(5) {
        let _ = runtime::ipc::remove_run_leftovers(prefix);
        if shm_left(prefix).is_empty() {
            return;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Starts `stillwater run ARGS --out DIR/run` in the background, its stdout
/// and stderr in `DIR/stdout.txt` and `DIR/stderr.txt`; returns the guard
/// and the run directory.
pub fn spawn_run(dir: &Path, args: &[&str]) -> (ChildGuard, PathBuf) {
    let out = dir.join("run");
    let log = |n: &str| std::fs::File::create(dir.join(n)).expect("log file");
    let child = Command::new(bin("stillwater"))
        .arg("run")
        .args(args)
        .arg("--out")
        .arg(&out)
        .stdin(Stdio::null())
        .stdout(log("stdout.txt"))
        .stderr(log("stderr.txt"))
        .spawn()
        .expect("spawn stillwater run");
    (ChildGuard::new(child, Some(out.clone())), out)
}

/// The iceoryx2 prefix of a running stack, from its `supervisor.json`
/// (waits for the file, at most 30 s).
pub fn run_prefix(out: &Path) -> String {
    wait_for("supervisor.json", Duration::from_secs(30), || {
        let text = std::fs::read_to_string(out.join("supervisor.json")).ok()?;
        let v: serde_json::Value = serde_json::from_str(&text).ok()?;
        v["prefix"].as_str().map(str::to_string)
    })
}

/// Names in `/dev/shm` that start with `prefix`.
pub fn shm_left(prefix: &str) -> Vec<String> {
    std::fs::read_dir("/dev/shm")
        .expect("/dev/shm")
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(prefix))
        .collect()
}

/// Removes `stillwater-test-TAG-PID-*` directories whose PID is not alive.
fn remove_ended_runs(tag: &str) {
    let stem = format!("stillwater-test-{tag}-");
    let Ok(entries) = std::fs::read_dir(std::env::temp_dir()) else {
        return;
    };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(rest) = name.strip_prefix(&stem) else {
            continue;
        };
        // PID-NANOS: a tag that is a prefix of another (`fault` of
        // `fault-inject`) leaves a non-numeric part, and is skipped.
        let mut parts = rest.splitn(2, '-');
        let (Some(pid), Some(nanos)) = (parts.next(), parts.next()) else {
            continue;
        };
        let (Ok(pid), true) = (
            pid.parse::<u32>(),
            nanos.chars().all(|c| c.is_ascii_digit()),
        ) else {
            continue;
        };
        if pid != std::process::id() && !Path::new(&format!("/proc/{pid}")).exists() {
            let _ = std::fs::remove_dir_all(e.path());
        }
    }
}
