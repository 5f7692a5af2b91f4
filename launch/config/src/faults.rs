//! Fault plans of `stillwater run`: the schema of `[[faults]]` and
//! `--fault`, checked before anything starts.
//!
//! A fault plan comes from `[[faults]]` entries of the launch file and from
//! `stillwater run --fault "..."` (appended to them), e.g.
//! `kill controller @5s`, `stop estimator @8s for 300ms`,
//! `stall @4s for 30ms` (every stage of the control chain stopped at
//! once, as a stall of the host stops them), `kill-supervisor @6s`. Times are *scenario* time (sim-hardware's cycle ×
//! 1 ms, as in the trace); `for` is wall time. Everything is checked before
//! anything starts ([`plan`]); a refused entry names its key.
//!
//! A `--fault` naming a sensor instead of a process is a fault of the
//! simulated sensor ([`sim_hardware::faults`], `[[sim.sensor_faults]]`):
//! `stop gyro_p @4s`, `stick accel_o @4s for 2s`, `jump gyro_o @4s by 0.5`
//! (`for` in scenario time there: the simulated hardware applies it at
//! its cycle, in `stillwater sim` as in `stillwater run`).

use serde::{Deserialize, Serialize};

use shared_types::topology;

pub use sim_hardware::faults::{SensorFaultEntry, SENSOR_NAMES};

/// One `[[faults]]` entry (also what `--fault` is parsed into).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultEntry {
    /// Scenario time of the fault (s).
    pub at_s: f64,
    /// "kill" (SIGKILL), "stop" (SIGSTOP, then SIGCONT after `for_ms`),
    /// "stall" (a stop of every stage of the control chain at once),
    /// "kill-supervisor" (the supervisor SIGKILLs itself).
    pub kind: String,
    /// The process ("sim-hardware", "sensor", ..., "recorder"); none for
    /// "stall" and "kill-supervisor".
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub process: Option<String>,
    /// How long a "stop" or "stall" lasts (ms, wall time).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub for_ms: Option<u64>,
}

/// What a planned fault does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FaultKind {
    /// SIGKILL to the process.
    Kill,
    /// SIGSTOP, SIGCONT after `for_ms`.
    Stop,
    /// SIGSTOP to every process of the control path (the topology's
    /// hardware and [`topology::Role::Stage`] processes) at once, SIGCONT
    /// after `for_ms`: the chain stalls as on a host that runs none of it.
    /// The hardware's clock then catches up cycle by cycle: the plant moved
    /// and the drives timed out over the stall as real ones would.
    Stall,
    /// The supervisor SIGKILLs itself.
    KillSupervisor,
}

/// A checked planned fault.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannedFault {
    /// Scenario time (s).
    pub at_s: f64,
    /// What.
    pub kind: FaultKind,
    /// To whom (not for [`FaultKind::KillSupervisor`] and
    /// [`FaultKind::Stall`]).
    pub process: Option<&'static str>,
    /// For [`FaultKind::Stop`] and [`FaultKind::Stall`]: how long (ms).
    pub for_ms: u64,
    /// The entry as written, for logs.
    pub text: String,
}

/// A refused fault plan entry.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{key}: {message}")]
pub struct PlanError {
    /// `faults[i].field` or `--fault[i]`.
    pub key: String,
    /// What is wrong.
    pub message: String,
}

fn parse_time_ms(s: &str) -> Option<f64> {
    let s = s.trim();
    let (num, scale) = if let Some(n) = s.strip_suffix("ms") {
        (n, 1.0)
    } else if let Some(n) = s.strip_suffix('s') {
        (n, 1000.0)
    } else {
        return None;
    };
    let v: f64 = num.trim().parse().ok()?;
    Some(v * scale)
}

/// Parses one `--fault` text: `KIND [PROCESS] @TIME [for DURATION]`,
/// TIME and DURATION with a unit (`s` or `ms`).
pub fn parse_cli(text: &str) -> Result<FaultEntry, String> {
    let words: Vec<&str> = text.split_whitespace().collect();
    let usage = "expected `kill NAME @3s`, `stop NAME @3s for 400ms`, `stall @3s for 30ms` \
                 or `kill-supervisor @3s`";
    let Some((&kind, rest)) = words.split_first() else {
        return Err(format!("empty; {usage}"));
    };
    let (process, rest) = match rest.split_first() {
        Some((w, r)) if !w.starts_with('@') => (Some(w.to_string()), r),
        _ => (None, rest),
    };
    let Some((at, rest)) = rest.split_first() else {
        return Err(format!("no time (`@3s`); {usage}"));
    };
    let at_ms = at
        .strip_prefix('@')
        .and_then(parse_time_ms)
        .ok_or_else(|| format!("bad time {at:?} (e.g. `@3s`, `@2500ms`); {usage}"))?;
    let for_ms = match rest {
        [] => None,
        ["for", d] => {
            let ms = parse_time_ms(d)
                .ok_or_else(|| format!("bad duration {d:?} (e.g. `400ms`, `1s`); {usage}"))?;
            if !(ms.is_finite() && ms >= 0.0) {
                return Err(format!("bad duration {d:?}: must be >= 0"));
            }
            Some(ms.round() as u64)
        }
        _ => return Err(format!("unexpected {:?}; {usage}", rest.join(" "))),
    };
    Ok(FaultEntry {
        at_s: at_ms / 1000.0,
        kind: kind.to_string(),
        process,
        for_ms,
    })
}

/// One `--fault` text: a fault of a process (the supervisor injects it)
/// or of a simulated sensor (the hardware does).
#[derive(Debug, Clone, PartialEq)]
pub enum CliFault {
    Process(FaultEntry),
    Sensor(SensorFaultEntry),
}

/// Parses one `--fault` text; a sensor's name as its second word makes it
/// a sensor fault: `KIND SENSOR @TIME [by X] [for DURATION]`.
pub fn parse_cli_any(text: &str) -> Result<CliFault, String> {
    let words: Vec<&str> = text.split_whitespace().collect();
    let Some((&kind, rest)) = words.split_first() else {
        return parse_cli(text).map(CliFault::Process);
    };
    // a sensor's name makes it a sensor fault, and so do the kinds only a
    // sensor has (an unknown sensor is then named as such)
    let sensor_kind = matches!(kind, "stick" | "jump");
    let Some((&sensor, rest)) = rest
        .split_first()
        .filter(|(w, _)| sensor_kind || SENSOR_NAMES.contains(*w))
    else {
        return parse_cli(text).map(CliFault::Process);
    };
    let usage = "expected `stop SENSOR @4s`, `stick SENSOR @4s for 2s` or \
                 `jump SENSOR @4s by 0.5 [for 1s]`";
    let Some((at, mut rest)) = rest.split_first() else {
        return Err(format!("no time (`@4s`); {usage}"));
    };
    let at_ms = at
        .strip_prefix('@')
        .and_then(parse_time_ms)
        .ok_or_else(|| format!("bad time {at:?} (e.g. `@4s`, `@2500ms`); {usage}"))?;
    let (mut by, mut for_s) = (None, None);
    while let [word, value, more @ ..] = rest {
        match *word {
            "by" if by.is_none() => {
                by = Some(
                    value
                        .parse::<f64>()
                        .map_err(|_| format!("bad jump {value:?} (a number); {usage}"))?,
                )
            }
            "for" if for_s.is_none() => {
                let ms = parse_time_ms(value)
                    .ok_or_else(|| format!("bad duration {value:?} (e.g. `2s`); {usage}"))?;
                for_s = Some(ms / 1000.0);
            }
            _ => break,
        }
        rest = more;
    }
    if !rest.is_empty() {
        return Err(format!("unexpected {:?}; {usage}", rest.join(" ")));
    }
    Ok(CliFault::Sensor(SensorFaultEntry {
        at_s: at_ms / 1000.0,
        sensor: sensor.to_string(),
        kind: kind.to_string(),
        for_s,
        by,
    }))
}

/// Appends the `--fault` texts `texts` to `cfg`: process faults to its
/// `[[faults]]`, sensor faults to `[[sim.sensor_faults]]` (each checked, and
/// before the end of a bounded run). Returns how many process faults came
/// from the texts; `processes: false` (the lockstep simulator, which has no
/// processes) refuses a process fault.
pub fn add_cli(
    cfg: &mut crate::LaunchConfig,
    texts: &[String],
    processes: bool,
) -> Result<usize, PlanError> {
    let mut n = 0;
    for (i, text) in texts.iter().enumerate() {
        let err = |message: String| PlanError {
            key: format!("--fault[{i}]"),
            message: format!("{text:?}: {message}"),
        };
        match parse_cli_any(text).map_err(err)? {
            CliFault::Process(_) if !processes => {
                return Err(err(
                    "a fault of a process needs the process stack (`stillwater run`); \
                     the lockstep simulator takes sensor faults"
                        .into(),
                ))
            }
            CliFault::Process(f) => {
                cfg.faults.push(f);
                n += 1;
            }
            CliFault::Sensor(f) => {
                f.check(&format!("--fault[{i}]"))
                    .map_err(|e| err(e.to_string()))?;
                cfg.sim.sensor_faults.push(f);
            }
        }
    }
    check_sensor_times(cfg)?;
    Ok(n)
}

/// Every sensor fault of `cfg` begins before the end of a bounded run.
pub fn check_sensor_times(cfg: &crate::LaunchConfig) -> Result<(), PlanError> {
    if cfg.run.until_stopped {
        return Ok(());
    }
    let d = cfg.run.duration_s;
    match cfg.sim.sensor_faults.iter().position(|f| f.at_s >= d) {
        Some(i) => Err(PlanError {
            key: format!("sim.sensor_faults[{i}].at_s"),
            message: format!(
                "{} s is not before the end of the run (run.duration_s = {d})",
                cfg.sim.sensor_faults[i].at_s
            ),
        }),
        None => Ok(()),
    }
}

/// Checks the fault plan of a run lasting `duration_s`: every entry of
/// `entries` (keys `faults[i].…`, or `--fault[i]` for the last `n_cli`,
/// which came from the command line). Sorted by time.
pub fn plan(
    entries: &[FaultEntry],
    n_cli: usize,
    duration_s: f64,
) -> Result<Vec<PlannedFault>, PlanError> {
    let names: Vec<&str> = topology::start_order().iter().map(|p| p.name).collect();
    let n_file = entries.len().saturating_sub(n_cli);
    let mut out = Vec::new();
    for (i, e) in entries.iter().enumerate() {
        let key = |field: &str| {
            if i >= n_file {
                format!("--fault[{}] ({field})", i - n_file)
            } else {
                format!("faults[{i}].{field}")
            }
        };
        let err = |field: &str, message: String| PlanError {
            key: key(field),
            message,
        };
        if !(e.at_s.is_finite() && e.at_s >= 0.0) {
            return Err(err(
                "at_s",
                format!("must be a time >= 0 s, got {}", e.at_s),
            ));
        }
        if e.at_s >= duration_s {
            return Err(err(
                "at_s",
                format!(
                    "{} s is not before the end of the run (run.duration_s = {duration_s})",
                    e.at_s
                ),
            ));
        }
        let kind = match e.kind.as_str() {
            "kill" => FaultKind::Kill,
            "stop" => FaultKind::Stop,
            "stall" => FaultKind::Stall,
            "kill-supervisor" => FaultKind::KillSupervisor,
            k => {
                return Err(err(
                    "kind",
                    format!(
                        "unknown kind {k:?}: one of \"kill\", \"stop\", \"stall\", \
                         \"kill-supervisor\""
                    ),
                ))
            }
        };
        let process = match (kind, &e.process) {
            (FaultKind::KillSupervisor | FaultKind::Stall, None) => None,
            (FaultKind::KillSupervisor | FaultKind::Stall, Some(p)) => {
                return Err(err(
                    "process",
                    format!("{} takes no process, got {p:?}", e.kind),
                ))
            }
            (_, None) => return Err(err("process", "missing: which process".into())),
            (_, Some(p)) => match names.iter().find(|n| **n == p.as_str()) {
                Some(n) => Some(*n),
                None => {
                    return Err(err(
                        "process",
                        format!("unknown process {p:?}: one of {}", names.join(", ")),
                    ))
                }
            },
        };
        let for_ms = match (kind, e.for_ms) {
            (FaultKind::Stop | FaultKind::Stall, Some(ms)) if ms > 0 && ms <= 600_000 => ms,
            (FaultKind::Stop | FaultKind::Stall, Some(ms)) => {
                return Err(err("for_ms", format!("must be in 1..=600000 ms, got {ms}")))
            }
            (FaultKind::Stop | FaultKind::Stall, None) => {
                return Err(err(
                    "for_ms",
                    format!("missing: how long the {} lasts", e.kind),
                ))
            }
            (_, Some(_)) => {
                return Err(err(
                    "for_ms",
                    format!("only for \"stop\" and \"stall\", not {:?}", e.kind),
                ))
            }
            (_, None) => 0,
        };
        let text = match (process, kind) {
            (None, FaultKind::Stall) => format!("stall @{}s for {for_ms}ms", e.at_s),
            (None, _) => format!("kill-supervisor @{}s", e.at_s),
            (Some(p), FaultKind::Stop) => format!("stop {p} @{}s for {for_ms}ms", e.at_s),
            (Some(p), _) => format!("kill {p} @{}s", e.at_s),
        };
        out.push(PlannedFault {
            at_s: e.at_s,
            kind,
            process,
            for_ms,
            text,
        });
    }
    out.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cli_faults_parse() {
        let e = parse_cli("kill controller @5s").unwrap();
        assert_eq!(e.kind, "kill");
        assert_eq!(e.process.as_deref(), Some("controller"));
        assert_eq!(e.at_s, 5.0);
        let e = parse_cli("stop estimator @8s for 300ms").unwrap();
        assert_eq!(e.for_ms, Some(300));
        let e = parse_cli("kill-supervisor @2500ms").unwrap();
        assert_eq!(e.process, None);
        assert_eq!(e.at_s, 2.5);
        let e = parse_cli("stall @4s for 30ms").unwrap();
        assert_eq!(
            (e.kind.as_str(), e.process, e.for_ms),
            ("stall", None, Some(30))
        );
        assert!(parse_cli("kill controller 5s").is_err());
        assert!(parse_cli("stop estimator @8s for").is_err());
        assert!(parse_cli("").is_err());
    }

    #[test]
    fn plans_are_checked_with_their_key() {
        let ok = |s: &str| parse_cli(s).unwrap();
        let p = plan(
            &[
                ok("stop estimator @2s for 300ms"),
                ok("kill controller @1s"),
            ],
            1,
            5.0,
        )
        .unwrap();
        assert_eq!(p[0].process, Some("controller"));
        assert_eq!(p[1].kind, FaultKind::Stop);
        let e = plan(&[ok("kill nobody @1s")], 0, 5.0).unwrap_err();
        assert_eq!(e.key, "faults[0].process");
        let mut neg = ok("kill sensor @1s");
        neg.at_s = -1.0;
        let e = plan(&[neg], 1, 5.0).unwrap_err();
        assert!(e.key.starts_with("--fault[0]"), "{e}");
        let e = plan(&[ok("kill sensor @6s")], 0, 5.0).unwrap_err();
        assert_eq!(e.key, "faults[0].at_s");
        let e = plan(&[ok("stop sensor @1s")], 0, 5.0).unwrap_err();
        assert_eq!(e.key, "faults[0].for_ms");
        let e = plan(&[ok("kill sensor @1s for 3ms")], 0, 5.0).unwrap_err();
        assert_eq!(e.key, "faults[0].for_ms");
        let e = plan(&[ok("kill-supervisor sensor @1s")], 0, 5.0).unwrap_err();
        assert_eq!(e.key, "faults[0].process");
        let e = plan(&[ok("explode sensor @1s")], 0, 5.0).unwrap_err();
        assert_eq!(e.key, "faults[0].kind");
        let p = plan(&[ok("stall @1s for 30ms")], 0, 5.0).unwrap();
        assert_eq!(
            (p[0].kind, p[0].process, p[0].for_ms),
            (FaultKind::Stall, None, 30)
        );
        assert_eq!(p[0].text, "stall @1s for 30ms");
        let e = plan(&[ok("stall @1s")], 0, 5.0).unwrap_err();
        assert_eq!(e.key, "faults[0].for_ms");
        let e = plan(&[ok("stall sensor @1s for 30ms")], 0, 5.0).unwrap_err();
        assert_eq!(e.key, "faults[0].process");
    }
}
