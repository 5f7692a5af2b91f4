//! The registry of running supervisors (`/tmp/stillwater-runs/<pid>.json`:
//! pid, run directory, prefix), for `stillwater inject` without `--run`.

use std::path::{Path, PathBuf};

/// Where a running supervisor registers its run (`<pid>.json`: its pid and
/// run directory), for `stillwater inject` without `--run`.
pub const RUNS_REGISTRY: &str = "/tmp/stillwater-runs";

/// This supervisor's entry.
pub fn registry_file() -> PathBuf {
    Path::new(RUNS_REGISTRY).join(format!("{}.json", std::process::id()))
}

/// Registers this supervisor's run.
pub fn register_run(dir: &Path, prefix: &str) {
    let _ = std::fs::create_dir_all(RUNS_REGISTRY);
    let v = serde_json::json!({ "pid": std::process::id(), "run_dir": dir, "prefix": prefix });
    let _ = std::fs::write(registry_file(), v.to_string() + "\n");
}

/// The run directory of the newest run in [`RUNS_REGISTRY`] whose
/// supervisor is alive.
pub fn newest_registered_run() -> Option<PathBuf> {
    let rd = std::fs::read_dir(RUNS_REGISTRY).ok()?;
    let mut best: Option<(std::time::SystemTime, PathBuf)> = None;
    for e in rd.flatten() {
        let Ok(text) = std::fs::read_to_string(e.path()) else {
            continue;
        };
        let Ok(v) = serde_json::from_str::<serde_json::Value>(&text) else {
            continue;
        };
        let (Some(pid), Some(dir)) = (v["pid"].as_u64(), v["run_dir"].as_str()) else {
            continue;
        };
        if !Path::new(&format!("/proc/{pid}")).exists() {
            continue;
        }
        let t = e
            .metadata()
            .and_then(|m| m.modified())
            .unwrap_or(std::time::UNIX_EPOCH);
        if best.as_ref().is_none_or(|(bt, _)| t > *bt) {
            best = Some((t, PathBuf::from(dir)));
        }
    }
    best.map(|(_, d)| d)
}
