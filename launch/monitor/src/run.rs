//! The run being watched: which run directory (`--run`, else the newest
//! registered run whose supervisor is alive), what its `supervisor.json`
//! says (the supervisor's pid, the iceoryx2 prefix, each child's pid, epoch
//! and restarts), and whether a pid is alive (`/proc/PID/stat`: present,
//! not a zombie, and still a child of the supervisor).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// One child of the supervisor, as `supervisor.json` records it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChildInfo {
    /// Its pid.
    pub pid: u32,
    /// The publisher epoch of this start.
    pub epoch: u32,
    /// Restarts so far (`None`: an older supervisor that does not say).
    pub restarts: Option<u32>,
    /// Its pid was alive at the last [`RunInfo::check_liveness`].
    pub alive: bool,
}

/// What `supervisor.json` says about a run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunInfo {
    /// The run directory.
    pub dir: PathBuf,
    /// The supervisor's pid.
    pub supervisor_pid: u32,
    /// The run's iceoryx2 prefix.
    pub prefix: String,
    /// The supervisor was alive at the last [`RunInfo::check_liveness`].
    pub supervisor_alive: bool,
    /// The children started so far, by name.
    pub children: BTreeMap<String, ChildInfo>,
}

impl RunInfo {
    /// The child called `name`, if it was started.
    pub fn child(&self, name: &str) -> Option<ChildInfo> {
        self.children.get(name).copied()
    }

    /// Looks at the supervisor's and every child's pid now.
    pub fn check_liveness(&mut self) {
        self.supervisor_alive = pid_alive(self.supervisor_pid, None);
        let sup = self.supervisor_pid;
        for c in self.children.values_mut() {
            c.alive = pid_alive(c.pid, Some(sup));
        }
    }
}

/// The run directory to watch: `run` if given, else the newest registered
/// run whose supervisor is alive. `Err`: what to tell the user.
pub fn locate(run: Option<&Path>) -> Result<PathBuf, String> {
    match run {
        Some(d) => Ok(d.to_path_buf()),
        None => launch_supervisor::newest_registered_run().ok_or_else(|| {
            format!(
                "no running stack registered in {} (start one with `stillwater run`, or give \
                 --run DIR)",
                launch_supervisor::RUNS_REGISTRY
            )
        }),
    }
}

/// Parses the text of a `supervisor.json` of run directory `dir`.
pub fn parse_supervisor_json(dir: &Path, text: &str) -> Result<RunInfo, String> {
    let v: serde_json::Value = serde_json::from_str(text).map_err(|e| format!("not JSON: {e}"))?;
    let supervisor_pid = v["pid"]
        .as_u64()
        .and_then(|p| u32::try_from(p).ok())
        .filter(|p| *p > 0)
        .ok_or("no supervisor pid")?;
    let prefix = v["prefix"]
        .as_str()
        .filter(|p| !p.is_empty())
        .ok_or("no iceoryx2 prefix")?
        .to_string();
    let mut children = BTreeMap::new();
    if let Some(obj) = v["children"].as_object() {
        for (name, c) in obj {
            let num = |k: &str| c[k].as_u64().and_then(|x| u32::try_from(x).ok());
            let (Some(pid), Some(epoch)) = (num("pid").filter(|p| *p > 0), num("epoch")) else {
                continue;
            };
            children.insert(
                name.clone(),
                ChildInfo {
                    pid,
                    epoch,
                    restarts: num("restarts"),
                    alive: false,
                },
            );
        }
    }
    Ok(RunInfo {
        dir: dir.to_path_buf(),
        supervisor_pid,
        prefix,
        supervisor_alive: false,
        children,
    })
}

/// Reads `DIR/supervisor.json`. `Err`: what to tell the user.
pub fn read_run(dir: &Path) -> Result<RunInfo, String> {
    let path = dir.join("supervisor.json");
    let text = std::fs::read_to_string(&path).map_err(|e| {
        format!(
            "cannot read {} ({e}): is a stack running there?",
            path.display()
        )
    })?;
    parse_supervisor_json(dir, &text).map_err(|e| format!("{}: {e}", path.display()))
}

/// The state letter and the parent pid in the text of `/proc/PID/stat`
/// (`PID (COMM) S PPID ...`; COMM may hold spaces and parentheses).
pub fn parse_stat(text: &str) -> Option<(char, u32)> {
    let (_, rest) = text.rsplit_once(')')?;
    let mut f = rest.split_whitespace();
    let state = f.next()?.chars().next()?;
    let ppid = f.next()?.parse().ok()?;
    Some((state, ppid))
}

/// True if `pid` runs (not a zombie, not dead) and, if `parent` is given,
/// is still its child (not a stranger that reused the pid).
pub fn pid_alive(pid: u32, parent: Option<u32>) -> bool {
    if pid == 0 {
        return false;
    }
    let Ok(text) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
        return false;
    };
    match parse_stat(&text) {
        Some((state, ppid)) => {
            !matches!(state, 'Z' | 'X' | 'x') && parent.is_none_or(|p| p == ppid)
        }
        None => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn supervisor_json_parses_with_and_without_restarts() {
        let text = r#"{
          "pid": 4242, "prefix": "sw4242_ab12_", "run_dir": "/tmp/r",
          "children": {
            "controller": { "pid": 4300, "epoch": 77, "restarts": 2 },
            "sensor": { "pid": 4301, "epoch": 78 },
            "broken": { "pid": "x", "epoch": 1 },
            "zero": { "pid": 0, "epoch": 1 }
          }
        }"#;
        let r = parse_supervisor_json(Path::new("/tmp/r"), text).unwrap();
        assert_eq!(r.supervisor_pid, 4242);
        assert_eq!(r.prefix, "sw4242_ab12_");
        assert_eq!(
            r.child("controller"),
            Some(ChildInfo {
                pid: 4300,
                epoch: 77,
                restarts: Some(2),
                alive: false,
            })
        );
        assert_eq!(r.child("sensor").and_then(|c| c.restarts), None);
        assert_eq!(r.child("broken"), None);
        assert_eq!(r.child("zero"), None);
        assert!(parse_supervisor_json(Path::new("."), "{").is_err());
        assert!(parse_supervisor_json(Path::new("."), r#"{"pid": 1}"#).is_err());
        assert!(parse_supervisor_json(Path::new("."), r#"{"prefix": "p"}"#).is_err());
    }

    #[test]
    fn proc_stat_and_liveness() {
        assert_eq!(
            parse_stat("123 (stillwater-con) S 99 123 123 0 -1"),
            Some(('S', 99))
        );
        assert_eq!(parse_stat("7 (a) b) (c) Z 1 7"), Some(('Z', 1)));
        assert_eq!(parse_stat("garbage"), None);
        let me = std::process::id();
        assert!(pid_alive(me, None));
        let parent = parse_stat(&std::fs::read_to_string("/proc/self/stat").unwrap())
            .unwrap()
            .1;
        assert!(pid_alive(me, Some(parent)));
        assert!(!pid_alive(me, Some(parent.wrapping_add(1))));
        assert!(!pid_alive(0, None));
    }
}
