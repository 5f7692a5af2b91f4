//! Facts about the machine the stack runs on: for the benchmark's result
//! and the context of a recording.

use serde::Serialize;

/// Facts of this machine.
#[derive(Debug, Clone, Serialize)]
pub struct Machine {
    /// `model name` of /proc/cpuinfo.
    pub cpu_model: String,
    /// CPUs configured.
    pub cores: usize,
    /// `uname -r` (/proc/sys/kernel/osrelease).
    pub kernel: String,
    /// `uname -v` (/proc/sys/kernel/version).
    pub kernel_version: String,
    /// PREEMPT_RT, PREEMPT_DYNAMIC, PREEMPT, or "none/voluntary".
    pub preemption: String,
    /// /sys/kernel/debug/sched/preempt, if readable (the active mode in brackets).
    pub preempt_mode: Option<String>,
    /// /sys/devices/system/cpu/isolated, if any.
    pub isolated_cpus: Option<String>,
}

fn read_trim(path: &str) -> Option<String> {
    std::fs::read_to_string(path)
        .ok()
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
}

/// Reads [`Machine`].
pub fn machine() -> Machine {
    let cpu_model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, v)| v.trim().to_string())
        })
        .unwrap_or_else(|| "unknown".into());
    let kernel = read_trim("/proc/sys/kernel/osrelease").unwrap_or_else(|| "unknown".into());
    let kernel_version = read_trim("/proc/sys/kernel/version").unwrap_or_default();
    let version = read_trim("/proc/version").unwrap_or_default();
    let rt = read_trim("/sys/kernel/realtime").is_some_and(|s| s == "1");
    let text = format!("{kernel_version} {version}");
    let preemption = if rt || text.contains("PREEMPT_RT") {
        "PREEMPT_RT"
    } else if text.contains("PREEMPT_DYNAMIC") {
        "PREEMPT_DYNAMIC"
    } else if text.contains("PREEMPT") {
        "PREEMPT"
    } else {
        "none/voluntary"
    }
    .to_string();
    Machine {
        cpu_model,
        cores: crate::rt::cpu_count(),
        kernel,
        kernel_version,
        preemption,
        preempt_mode: read_trim("/sys/kernel/debug/sched/preempt"),
        isolated_cpus: read_trim("/sys/devices/system/cpu/isolated"),
    }
}

impl Machine {
    /// The facts as key-value pairs (a recording's `machine` metadata),
    /// with the host's name.
    pub fn pairs(&self) -> std::collections::BTreeMap<String, String> {
        let mut m = std::collections::BTreeMap::new();
        let host = read_trim("/proc/sys/kernel/hostname").unwrap_or_else(|| "unknown".into());
        m.insert("hostname".into(), host);
        m.insert("cpu_model".into(), self.cpu_model.clone());
        m.insert("cores".into(), self.cores.to_string());
        m.insert("kernel".into(), self.kernel.clone());
        m.insert("kernel_version".into(), self.kernel_version.clone());
        m.insert("preemption".into(), self.preemption.clone());
        if let Some(p) = &self.preempt_mode {
            m.insert("preempt_mode".into(), p.clone());
        }
        if let Some(i) = &self.isolated_cpus {
            m.insert("isolated_cpus".into(), i.clone());
        }
        m
    }
}
