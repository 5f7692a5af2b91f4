//! The children of a run: each started by its binary with the process
//! contract's arguments, its output in `DIR/NAME.log`, in a process group of
//! its own, dying with the supervisor; signalled by its own pid only; stopped
//! with SIGTERM, then SIGKILL after [`TERM_TIMEOUT`]. `stillwater bench`
//! starts its processes with the same [`Proc`].

use std::collections::BTreeMap;
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use launch_report::report::ProcessExit;
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use runtime::ipc::PREFIX_ENV;
use runtime::parent::SUPERVISOR_PID_ENV;
use shared_types::topology;

use crate::{DRAIN_GRACE, POLL, READY_TIMEOUT, TERM_TIMEOUT};

/// One child process, known by the pid it was started with: signalled by
/// that pid only while it is not yet reaped (so the pid is still ours).
pub struct Proc {
    /// Its name in the run (file names, logs).
    pub name: &'static str,
    child: Child,
    /// Its pid.
    pub pid: u32,
    /// Its log file (stdout and stderr).
    pub log: PathBuf,
    status: Option<ExitStatus>,
    /// How it was stopped: "by itself", "SIGTERM", "SIGKILL after timeout", ...
    pub stopped: &'static str,
    /// The publisher epoch it was started with (0: none).
    pub epoch: u32,
}

impl Proc {
    /// Starts `cmd` as the child `name`: stdin from /dev/null, stdout and
    /// stderr to `log` (appended to if `append`), in a process group of its
    /// own (a Ctrl-C reaches the supervisor only), told the supervisor's pid
    /// (it dies with it: `runtime::parent`), without colours in its log.
    pub fn spawn(
        name: &'static str,
        mut cmd: Command,
        log: &Path,
        append: bool,
        epoch: u32,
    ) -> Result<Proc, String> {
        let out = std::fs::OpenOptions::new()
            .create(true)
            .write(true)
            .append(append)
            .truncate(!append)
            .open(log)
            .map_err(|e| format!("cannot create {}: {e}", log.display()))?;
        let err = out
            .try_clone()
            .map_err(|e| format!("cannot open {}: {e}", log.display()))?;
        let child = cmd
            .env(SUPERVISOR_PID_ENV, std::process::id().to_string())
            .env("NO_COLOR", "1")
            .stdin(Stdio::null())
            .stdout(out)
            .stderr(err)
            .process_group(0)
            .spawn()
            .map_err(|e| format!("cannot start {}: {e}", cmd.get_program().to_string_lossy()))?;
        let pid = child.id();
        tracing::debug!(name, pid, epoch, "started");
        Ok(Proc {
            name,
            child,
            pid,
            log: log.to_path_buf(),
            status: None,
            stopped: "by itself",
            epoch,
        })
    }

    /// Waits until `path` exists and is not empty (a `.ready` file), at
    /// most `timeout`; fails if the child exits first or shutdown is
    /// requested.
    pub fn wait_file(&mut self, path: &Path, timeout: Duration) -> Result<(), Stop> {
        let t0 = Instant::now();
        loop {
            if std::fs::metadata(path).is_ok_and(|m| m.len() > 0) {
                return Ok(());
            }
            if let Some(st) = self.poll() {
                return Err(Stop::Failed(format!(
                    "{} exited ({}) before it was ready: see {}",
                    self.name,
                    describe(st),
                    self.log.display()
                )));
            }
            if runtime::shutdown::shutdown_requested() {
                return Err(Stop::Interrupted);
            }
            if t0.elapsed() >= timeout {
                return Err(Stop::Failed(format!(
                    "{} did not get ready within {timeout:?} (no {}): see {}",
                    self.name,
                    path.display(),
                    self.log.display()
                )));
            }
            std::thread::sleep(POLL);
        }
    }

    /// Its exit status, if it has exited (reaped now if it just did).
    pub fn poll(&mut self) -> Option<ExitStatus> {
        if self.status.is_none() {
            if let Ok(Some(st)) = self.child.try_wait() {
                self.status = Some(st);
            }
        }
        self.status
    }

    /// Waits for the exit (after a SIGKILL) and keeps the status.
    pub fn reap(&mut self) -> std::io::Result<ExitStatus> {
        let st = self.child.wait()?;
        self.status = Some(st);
        Ok(st)
    }

    /// Sends `sig` by pid, unless it has exited.
    pub fn signal(&self, sig: Signal) {
        if self.status.is_none() {
            // By pid, our own child only (not yet reaped, so the pid is still ours).
            let _ = kill(Pid::from_raw(self.pid as i32), sig);
        }
    }

    /// Waits up to `timeout` for the exit; true if it exited.
    pub fn wait_for(&mut self, timeout: Duration) -> bool {
        let t0 = Instant::now();
        loop {
            if self.poll().is_some() {
                return true;
            }
            if t0.elapsed() >= timeout {
                return false;
            }
            std::thread::sleep(POLL);
        }
    }

    /// SIGTERM (and SIGCONT, should it be stopped), [`TERM_TIMEOUT`] to
    /// exit, then SIGKILL.
    pub fn stop(&mut self) {
        if self.poll().is_some() {
            return;
        }
        self.signal(Signal::SIGTERM);
        // A stopped process (a fault plan's SIGSTOP) must run to exit.
        self.signal(Signal::SIGCONT);
        self.stopped = "SIGTERM";
        if !self.wait_for(TERM_TIMEOUT) {
            tracing::warn!(
                "{} did not exit within {:?} of SIGTERM: SIGKILL",
                self.name,
                TERM_TIMEOUT
            );
            self.signal(Signal::SIGKILL);
            self.stopped = "SIGKILL after timeout";
            let _ = self.child.wait().map(|st| self.status = Some(st));
        }
    }

    /// Its exit as `report.json` records it.
    pub fn exit(&self) -> ProcessExit {
        match self.status {
            Some(st) => ProcessExit {
                pid: self.pid,
                exit: describe(st),
                code: st.code(),
                signal: st.signal(),
                stopped: self.stopped.to_string(),
            },
            None => ProcessExit {
                pid: self.pid,
                exit: "unknown".into(),
                code: None,
                signal: None,
                stopped: self.stopped.to_string(),
            },
        }
    }
}

/// An exit status in words: `exit 0`, `signal 9 (SIGKILL)`.
pub fn describe(st: ExitStatus) -> String {
    match (st.code(), st.signal()) {
        (Some(c), _) => format!("exit {c}"),
        (None, Some(s)) => {
            let name = Signal::try_from(s).map(|x| x.as_str()).unwrap_or("?");
            format!("signal {s} ({name})")
        }
        _ => "unknown".into(),
    }
}

/// Why the start-up or the run stopped early.
#[derive(Debug)]
pub enum Stop {
    /// SIGINT or SIGTERM to the supervisor.
    Interrupted,
    /// A failure, in words.
    Failed(String),
}

/// The children of one run: their binaries, their shared arguments, and
/// each started process in start order.
pub struct Stack<'a> {
    /// The run directory.
    pub dir: &'a Path,
    /// The binary of each process.
    pub binaries: BTreeMap<&'static str, PathBuf>,
    /// The run's iceoryx2 prefix.
    pub prefix: String,
    /// The effective launch file.
    pub launch: PathBuf,
    /// The processes, in start order.
    pub procs: Vec<Proc>,
    starts: u32,
}

impl<'a> Stack<'a> {
    /// No process yet.
    pub fn new(
        dir: &'a Path,
        binaries: BTreeMap<&'static str, PathBuf>,
        prefix: String,
        launch: PathBuf,
    ) -> Self {
        Stack {
            dir,
            binaries,
            prefix,
            launch,
            procs: Vec::new(),
            starts: 0,
        }
    }

    /// Whether process `spec` runs in this stack (the standby chain only
    /// with `[redundancy] standby`: it has a binary then).
    pub fn runs(&self, spec: &topology::ProcessSpec) -> bool {
        self.binaries.contains_key(spec.name)
    }

    /// Starts process `name` and records it in `supervisor.json`.
    pub fn spawn(&mut self, name: &'static str) -> Result<(), Stop> {
        let p = self.start(name, None, false)?;
        self.procs.push(p);
        self.write_supervisor_json();
        Ok(())
    }

    /// Starts process `name` (a new epoch); `resume`: the hardware's
    /// `--resume FILE`; `append`: keep the log of the earlier instance.
    pub fn start(
        &mut self,
        name: &'static str,
        resume: Option<&Path>,
        append: bool,
    ) -> Result<Proc, Stop> {
        let bin = self
            .binaries
            .get(name)
            .cloned()
            .ok_or_else(|| Stop::Failed(format!("no binary for {name}")))?;
        self.starts += 1;
        let epoch = runtime::ipc::new_epoch()
            .wrapping_add(self.starts.wrapping_mul(7919))
            .max(1);
        let mut cmd = Command::new(&bin);
        if let Some(spec) = topology::process(name).filter(|s| s.program != s.name) {
            cmd.arg("--name").arg(spec.name);
        }
        if let Some(r) = resume {
            cmd.arg("--resume").arg(r);
        }
        cmd.arg("--launch")
            .arg(&self.launch)
            .arg("--run-dir")
            .arg(self.dir)
            .arg("--prefix")
            .arg(&self.prefix)
            .arg("--epoch")
            .arg(epoch.to_string())
            .env(PREFIX_ENV, &self.prefix);
        let log = self.dir.join(format!("{name}.log"));
        Proc::spawn(name, cmd, &log, append, epoch).map_err(Stop::Failed)
    }

    /// `DIR/supervisor.json`: the supervisor's pid, the prefix and each
    /// child's pid, epoch and restarts (rewritten at every (re)start), for
    /// `stillwater inject`, `stillwater top` and tests.
    ///
    /// `restarts` counts the instances of a child that replaced an earlier
    /// one in this run (the watchdog's `restarts_of`): a child whose pid or
    /// epoch differs from the one this run's previous `supervisor.json`
    /// recorded is one restart more than it had there.
    pub fn write_supervisor_json(&self) {
        let path = self.dir.join("supervisor.json");
        // The previous file, if this run (this supervisor, this prefix) wrote it.
        let previous = std::fs::read_to_string(&path)
            .ok()
            .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
            .filter(|v| {
                v["pid"].as_u64() == Some(u64::from(std::process::id()))
                    && v["prefix"].as_str() == Some(self.prefix.as_str())
            });
        let children: serde_json::Map<String, serde_json::Value> = self
            .procs
            .iter()
            .map(|p| {
                let before = previous.as_ref().map(|v| &v["children"][p.name]);
                let restarts = match before {
                    Some(b) if b.is_object() => {
                        let had = b["restarts"].as_u64().unwrap_or(0);
                        let same = b["pid"].as_u64() == Some(u64::from(p.pid))
                            && b["epoch"].as_u64() == Some(u64::from(p.epoch));
                        if same {
                            had
                        } else {
                            had + 1
                        }
                    }
                    _ => 0,
                };
                (
                    p.name.to_string(),
                    serde_json::json!({ "pid": p.pid, "epoch": p.epoch, "restarts": restarts }),
                )
            })
            .collect();
        let v = serde_json::json!({
            "pid": std::process::id(),
            "prefix": self.prefix,
            "run_dir": self.dir,
            "children": children,
        });
        let tmp = self.dir.join(".supervisor.json.tmp");
        let text = serde_json::to_string_pretty(&v).unwrap_or_default() + "\n";
        if let Err(e) = std::fs::write(&tmp, text).and_then(|()| std::fs::rename(&tmp, &path)) {
            tracing::warn!("cannot write {}: {e}", path.display());
        }
    }

    /// The position of process `name` in [`Self::procs`].
    pub fn index(&self, name: &str) -> Option<usize> {
        self.procs.iter().position(|p| p.name == name)
    }

    /// Waits for the last started process's `NAME.ready`.
    pub fn wait_ready(&mut self) -> Result<(), Stop> {
        let dir = self.dir;
        let p = self.procs.last_mut().expect("a process was started");
        let ready = dir.join(format!("{}.ready", p.name));
        p.wait_file(&ready, READY_TIMEOUT)
    }

    /// Stops everything still running: sim-hardware first (if it runs),
    /// then the rest at once, each with SIGTERM then SIGKILL.
    pub fn stop_all(&mut self, grace: bool) {
        if let Some(hw) = self
            .procs
            .iter_mut()
            .find(|p| p.name == topology::hardware().name)
        {
            hw.stop();
        }
        if grace {
            std::thread::sleep(DRAIN_GRACE);
        }
        for p in self.procs.iter_mut() {
            if p.poll().is_none() {
                p.signal(Signal::SIGTERM);
                p.signal(Signal::SIGCONT);
                p.stopped = "SIGTERM";
            }
        }
        for p in self.procs.iter_mut() {
            // `stop` sends SIGTERM again only if it is still running: harmless.
            if !p.wait_for(TERM_TIMEOUT) {
                p.stop();
            }
        }
    }
}
