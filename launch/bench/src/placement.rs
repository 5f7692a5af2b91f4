//! Where the benchmark's processes run: the placement presets and
//! `--no-rt`.

use launch_config::LaunchConfig;
use serde::Serialize;
use shared_types::topology::{self, ProcessSettings};

/// Where the five processes run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Placement {
    /// All five on the last CPU.
    SameCore,
    /// sim-hardware and sensor on CPU 0, the rest on CPU 1.
    Spread,
    /// The launch file's own `[processes.*].cpus`.
    Auto,
}

impl Placement {
    /// The CLI name.
    pub fn name(self) -> &'static str {
        match self {
            Placement::SameCore => "same-core",
            Placement::Spread => "spread",
            Placement::Auto => "auto",
        }
    }
}

fn settings_mut<'a>(cfg: &'a mut LaunchConfig, name: &str) -> &'a mut ProcessSettings {
    cfg.processes
        .get_mut(name)
        .expect("a process of the topology table")
}

/// Applies `placement` to the five processes' `cpus` for a machine of
/// `n_cpus` CPUs (the recorder keeps its own).
pub fn apply_placement(cfg: &mut LaunchConfig, placement: Placement, n_cpus: usize) {
    let last = n_cpus.saturating_sub(1);
    for name in topology::control_path().map(|p| p.name) {
        let cpus = match placement {
            Placement::Auto => continue,
            Placement::SameCore => vec![last],
            Placement::Spread => match name {
                "sim-hardware" | "sensor" => vec![0],
                _ => vec![1.min(last)],
            },
        };
        settings_mut(cfg, name).cpus = cpus;
    }
}

/// SCHED_OTHER and no mlockall for the five processes.
pub fn apply_no_rt(cfg: &mut LaunchConfig) {
    for name in topology::control_path().map(|p| p.name) {
        let s = settings_mut(cfg, name);
        s.realtime = false;
        s.mlockall = false;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn placements_set_the_five_processes_cpus() {
        let mut c = LaunchConfig::default();
        apply_placement(&mut c, Placement::SameCore, 2);
        for n in topology::control_path().map(|p| p.name) {
            assert_eq!(c.processes.get(n).unwrap().cpus, vec![1], "{n}");
        }
        apply_placement(&mut c, Placement::Spread, 2);
        assert_eq!(c.processes.get("sim-hardware").unwrap().cpus, vec![0]);
        assert_eq!(c.processes.get("sensor").unwrap().cpus, vec![0]);
        assert_eq!(c.processes.get("allocator").unwrap().cpus, vec![1]);
        // The recorder keeps the launch file's CPUs.
        assert_eq!(
            c.processes.get("recorder").unwrap().cpus,
            LaunchConfig::default()
                .processes
                .get("recorder")
                .unwrap()
                .cpus
        );
        let before = c.clone();
        apply_placement(&mut c, Placement::Auto, 2);
        assert_eq!(c, before);
        apply_no_rt(&mut c);
        let ctl = c.processes.get("controller").unwrap();
        assert!(!ctl.realtime && !ctl.mlockall);
    }
}
