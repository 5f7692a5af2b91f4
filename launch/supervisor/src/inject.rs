//! `stillwater inject`: a signal to one process of a running stack, found
//! through its supervisor's `supervisor.json`, and only if it is still that
//! supervisor's child.

use std::path::Path;

use anyhow::Context;
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;

/// `stillwater inject`: sends `signal` to process `name` of the stack
/// supervised in `run_dir` (its `supervisor.json`). Returns the pid.
pub fn inject(run_dir: &Path, name: &str, signal: Signal) -> anyhow::Result<u32> {
    let path = run_dir.join("supervisor.json");
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read {} (is a stack running there?)", path.display()))?;
    let v: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{}", path.display()))?;
    let sup = v["pid"].as_u64().context("supervisor.json has no pid")?;
    anyhow::ensure!(
        Path::new(&format!("/proc/{sup}")).exists(),
        "the supervisor (pid {sup}) of {} is not running",
        run_dir.display()
    );
    let pid = v["children"][name]["pid"]
        .as_u64()
        .with_context(|| format!("{} names no process {name:?}", path.display()))?
        as u32;
    // Only a child of that supervisor (its parent pid), never a stranger
    // that reused the pid.
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .with_context(|| format!("{name} (pid {pid}) is not running"))?;
    let ppid: Option<u64> = stat
        .rsplit_once(')')
        .and_then(|(_, rest)| rest.split_whitespace().nth(1))
        .and_then(|x| x.parse().ok());
    anyhow::ensure!(
        ppid == Some(sup),
        "pid {pid} is not a child of the supervisor {sup} any more"
    );
    kill(Pid::from_raw(pid as i32), signal)
        .with_context(|| format!("kill({pid}, {signal}) failed"))?;
    Ok(pid)
}
