//! `stillwater cmd`: the operator's commands to a running stack
//! (`docs/operating.md`).

use std::path::PathBuf;

use clap::{Args, Subcommand};
use launch_supervisor::operator::{self, Client, CmdError};
use shared_types::OpMode;

/// `stillwater cmd [--run DIR] COMMAND`.
#[derive(Debug, Args)]
pub struct CmdArgs {
    /// The run directory of the running stack (its supervisor.json);
    /// default: the newest running stack registered in /tmp/stillwater-runs/.
    #[arg(long, global = true)]
    pub run: Option<PathBuf>,
    /// Print the answer as JSON on stdout.
    #[arg(long, global = true)]
    pub json: bool,
    #[command(subcommand)]
    pub command: OpArgs,
}

/// One command.
#[derive(Debug, Subcommand)]
pub enum OpArgs {
    /// Hold the camera fixed in the world frame {S} at ROLL,PITCH,YAW (deg).
    WorldHold(Target),
    /// Hold the camera fixed relative to the catamaran {O} at ROLL,PITCH,YAW (deg).
    CarrierHold(Target),
    /// Follow the paper's Eq. 53 sine (demonstration).
    TrackSine(Slew),
    /// Slew to the stow attitude, then brake the winches.
    Park(Slew),
    /// Release the brake and return to the mode before the park.
    Unpark,
    /// Change nothing: print the mode and target in force.
    Status,
    /// The heading world-hold holds: `lock` (keep the camera's heading in
    /// the world) or `follow` (its pan follows the catamaran's heading
    /// through a low-pass of --tau seconds).
    Heading(HeadingArgs),
}

/// `heading lock|follow [--tau S]`.
#[derive(Debug, Args)]
pub struct HeadingArgs {
    #[arg(value_parser = ["lock", "follow"])]
    pub policy: String,
    /// The follow time constant (s, 0.1–600); default: the one in force.
    #[arg(long, value_name = "SECONDS")]
    pub tau: Option<f64>,
}

/// A target attitude.
#[derive(Debug, Args)]
pub struct Target {
    /// ROLL,PITCH,YAW in degrees (Z-Y-X Euler angles), e.g. `--deg 0,-10,25`.
    #[arg(long, value_name = "ROLL,PITCH,YAW", allow_hyphen_values = true, value_parser = parse_deg)]
    pub deg: [f64; 3],
    #[command(flatten)]
    pub slew: Slew,
}

/// A slew-rate limit.
#[derive(Debug, Args)]
pub struct Slew {
    /// Slew-rate limit of the move (deg/s); default and maximum: the launch
    /// file's operator.slew_max_deg_s.
    #[arg(long, value_name = "DEG_PER_S")]
    pub slew: Option<f64>,
}

/// `R,P,Y` in degrees. Numbers the controller must judge (NaN, inf, huge)
/// pass: it answers with the reason.
fn parse_deg(s: &str) -> Result<[f64; 3], String> {
    let v: Vec<&str> = s.split(',').map(str::trim).collect();
    if v.len() != 3 {
        return Err(format!(
            "expected ROLL,PITCH,YAW (three numbers), got {s:?}"
        ));
    }
    let mut out = [0.0; 3];
    for (o, x) in out.iter_mut().zip(&v) {
        *o = x
            .parse::<f64>()
            .map_err(|_| format!("{x:?} is not a number"))?;
    }
    Ok(out)
}

impl OpArgs {
    /// The `--slew` given, if any (deg/s).
    fn asked_slew(&self) -> Option<f64> {
        match self {
            OpArgs::WorldHold(t) | OpArgs::CarrierHold(t) => t.slew.slew,
            OpArgs::TrackSine(s) | OpArgs::Park(s) => s.slew,
            OpArgs::Unpark | OpArgs::Status | OpArgs::Heading(_) => None,
        }
    }

    /// The mode code, target (rad) and slew (rad/s; 0: the limit).
    fn wire(&self) -> (OpMode, [f64; 3], f64) {
        let slew = self.asked_slew().map_or(0.0, f64::to_radians);
        let rad = |t: &Target| t.deg.map(f64::to_radians);
        match self {
            OpArgs::WorldHold(t) => (OpMode::WorldHold, rad(t), slew),
            OpArgs::CarrierHold(t) => (OpMode::CarrierHold, rad(t), slew),
            OpArgs::TrackSine(_) => (OpMode::TrackSine, [0.0; 3], slew),
            OpArgs::Park(_) => (OpMode::Park, [0.0; 3], slew),
            OpArgs::Unpark => (OpMode::Unpark, [0.0; 3], 0.0),
            OpArgs::Status => (OpMode::Status, [0.0; 3], 0.0),
            OpArgs::Heading(h) if h.policy == "follow" => {
                (OpMode::HeadingFollow, [h.tau.unwrap_or(0.0), 0.0, 0.0], 0.0)
            }
            OpArgs::Heading(_) => (OpMode::HeadingLock, [0.0; 3], 0.0),
        }
    }
}

/// `stillwater cmd`: exit 0 accepted, 3 refused (the reason on stderr),
/// 2 bad usage (clap), 1 no stack answered within a second.
pub fn cmd_cmd(a: &CmdArgs) -> anyhow::Result<i32> {
    let (mode, target, slew) = a.command.wire();
    if let OpArgs::Heading(HeadingArgs { tau: Some(t), .. }) = &a.command {
        if !(0.1..=600.0).contains(t) {
            eprintln!("stillwater: cmd: --tau must be in [0.1, 600] s");
            return Ok(2);
        }
    }
    if a.command.asked_slew() == Some(0.0) {
        eprintln!("stillwater: cmd: --slew 0 would never arrive (leave it out for the limit)");
        return Ok(2);
    }
    let dir = match operator::run_dir(a.run.as_deref()) {
        Ok(d) => d,
        Err(e) => {
            eprintln!("stillwater: cmd: {e:#}");
            return Ok(1);
        }
    };
    let answer = operator::running_prefix(&dir)
        .and_then(|prefix| Client::open(&prefix))
        .and_then(|mut c| {
            let cmd = Client::command(mode as u32, target, slew);
            c.send(&cmd, operator::ANSWER_TIMEOUT)
        });
    let s = match answer {
        Ok(s) => s,
        Err(e @ (CmdError::NoStack(_) | CmdError::NoAnswer(_))) => {
            eprintln!("stillwater: cmd {}: {e}", mode.name());
            return Ok(1);
        }
    };
    if a.json {
        println!("{}", operator::answer_json(&s));
    }
    let line = operator::describe(&s);
    if s.accepted == 1 {
        if !a.json {
            println!("{line}");
        }
        Ok(0)
    } else {
        eprintln!("stillwater: cmd: {line}");
        Ok(3)
    }
}
