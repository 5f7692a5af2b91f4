//! `stillwater replay`: see [`ReplayArgs`] and `launch_replay`.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Args;
use launch_config::LaunchConfig;
use launch_replay::{replay, Replace};
use recorder::recording::{self, Channel, Clock, RunWriter, BUILD_COMMIT};

/// Replay a run's recording through the stages again, in lockstep with
/// the same stage code, and compare every replayed sample with the one
/// the run published, bit for bit. Exit 0: identical; 1: divergent (the
/// first divergent cycle, service and field are printed); 2: the
/// recording is refused (not there, foreign, corrupt or cut).
#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// A run directory holding a recording (`run.mcap`), of `stillwater
    /// run` or `stillwater sim`.
    pub run_dir: PathBuf,
    /// The processes whose recorded samples are taken as they were,
    /// comma-separated; the stages not named compute again. sim-hardware
    /// (the plant) is always among them.
    #[arg(long, default_value = "sim-hardware", value_name = "PROCESSES")]
    pub replace: String,
    /// How fast: 0 as fast as the stages compute; 1 at the recorded pace;
    /// X that many times the recorded pace.
    #[arg(long, default_value_t = 0.0)]
    pub speed: f64,
    /// Replay a recording with a cut or damaged file up to the damage
    /// (otherwise refused).
    #[arg(long)]
    pub partial: bool,
    /// Where the replay's recording (`run.mcap`: the samples replayed
    /// and those taken) and `replay.json` go.
    #[arg(long)]
    pub out: PathBuf,
}

/// `stillwater replay`.
pub fn cmd_replay(a: &ReplayArgs) -> anyhow::Result<i32> {
    let replace = match Replace::parse(&a.replace) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("stillwater: {e}");
            return Ok(2);
        }
    };
    if !(a.speed.is_finite() && a.speed >= 0.0) {
        eprintln!("stillwater: --speed must be 0 (as fast as it goes) or a positive factor");
        return Ok(2);
    }
    let same = |p: &std::path::Path| std::fs::canonicalize(p).ok();
    if a.out.exists() && same(&a.out) == same(&a.run_dir) {
        eprintln!(
            "stillwater: --out {} is the recorded run itself: the replay's own recording would replace it",
            a.out.display()
        );
        return Ok(2);
    }
    let rec = match recording::read_dir(&a.run_dir, &Channel::ALL) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("stillwater: replay refused: {e}");
            return Ok(2);
        }
    };
    let damage = rec.damage();
    if !damage.is_empty() {
        for d in &damage {
            eprintln!("stillwater: the recording is not whole: {d}");
        }
        if !a.partial {
            eprintln!("stillwater: replay refused (--partial replays up to the damage)");
            return Ok(2);
        }
    }
    let Some(toml_text) = rec.metadata.get("launch").and_then(|m| m.get("toml")) else {
        eprintln!(
            "stillwater: replay refused: {}: the recording holds no launch file (metadata `launch`)",
            a.run_dir.display()
        );
        return Ok(2);
    };
    let cfg = match LaunchConfig::load(Some((&a.run_dir.join("run.mcap"), toml_text)), &[]) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("stillwater: replay refused: the recording's launch file: {e}");
            return Ok(2);
        }
    };
    let recorded_by = rec
        .metadata
        .get("build")
        .and_then(|m| m.get("commit"))
        .cloned()
        .unwrap_or_else(|| "unknown".into());
    if recorded_by != BUILD_COMMIT {
        println!(
            "note: recorded by commit {recorded_by}, replayed by {BUILD_COMMIT}: a divergence may be the code's"
        );
    }

    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    recording::write::remove_all(&a.out)?;
    let clock = Clock {
        header_clock: "as recorded",
        unix_minus_header_ns: rec
            .metadata
            .get("clock")
            .and_then(|m| m.get("unix_minus_header_ns"))
            .and_then(|v| v.parse::<i128>().ok())
            .unwrap_or(0),
    };
    let ctx = recording::context(
        toml_text,
        "replay",
        "",
        runtime::machine::machine().pairs(),
        &clock,
    );
    let mut w = RunWriter::create(&a.out, cfg.record.settings(), ctx)?;
    let t0 = Instant::now();
    let first_stamp = rec.raw.first().map_or(0, |r| r.sample.header.stamp_ns);
    let speed = a.speed;
    let outcome = replay(&rec, &cfg, replace, |c| {
        if let Some(raw) = &c.raw {
            if speed > 0.0 {
                let due = raw.header.stamp_ns.saturating_sub(first_stamp) as f64 / speed;
                let due = Duration::from_nanos(due as u64);
                if let Some(wait) = due.checked_sub(t0.elapsed()) {
                    std::thread::sleep(wait);
                }
            }
        }
        let t = |h: &shared_types::Header| clock.unix_ns(h.stamp_ns);
        if let Some(x) = &c.raw {
            w.push(x, t(&x.header), t(&x.header))?;
        }
        if let Some(x) = &c.sense {
            w.push(x, t(&x.header), t(&x.header))?;
        }
        if let Some(x) = &c.est {
            w.push(x, t(&x.header), t(&x.header))?;
        }
        if let Some(x) = &c.torque {
            w.push(x, t(&x.header), t(&x.header))?;
        }
        if let Some(x) = &c.cmd {
            w.push(x, t(&x.header), t(&x.header))?;
        }
        for x in &c.status {
            w.push(x, t(&x.header), t(&x.header))?;
        }
        Ok(())
    })?;
    w.finish()?;
    let mut json = serde_json::to_value(&outcome)?;
    json["recording"] = serde_json::json!(a.run_dir.display().to_string());
    json["recorded_by"] = serde_json::json!(recorded_by);
    json["replayed_by"] = serde_json::json!(BUILD_COMMIT);
    json["damage"] = serde_json::json!(damage);
    std::fs::write(
        a.out.join("replay.json"),
        serde_json::to_string_pretty(&json)? + "\n",
    )?;
    print!("{}", outcome.summary());
    println!("wrote {}", a.out.display());
    Ok(if outcome.identical { 0 } else { 1 })
}
