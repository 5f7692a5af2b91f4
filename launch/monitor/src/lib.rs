//! `stillwater top`: a live monitor of a running stack.
//!
//! Per process its state, pid, epoch, restarts, cycle rate, compute
//! p50/p99 and input age p99 over the last second, deadline misses and
//! lost samples over the last 10 s; for the platform its mode and target,
//! attitude and error, cable tensions, brake state, and the operator's last
//! command and answer. Refreshed 10 times a second in the terminal
//! (`q`, Esc or Ctrl-C quits), or printed once (`--once`, as JSON with
//! `--json`) after observing the stack for [`ONCE_OBSERVE`].
//!
//! The crate, one concern a module:
//! - [`snapshot`]: the model (the JSON of `--once --json`) and the pure
//!   functions it is computed with;
//! - [`history`]: what was seen of a run, and the snapshot of it;
//! - [`run`]: which run, its `supervisor.json`, whether a pid is alive;
//! - [`collect`]: the polled subscribers on the run's prefix (none on the
//!   control path's wake-ups: no listener);
//! - [`tui`]: the screen, drawn with ratatui.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Context;
use ratatui::crossterm::event::{self, Event, KeyCode, KeyEvent, KeyEventKind, KeyModifiers};
use runtime::clock::monotonic_ns;
use runtime::shutdown::shutdown_requested;

pub mod collect;
pub mod history;
pub mod run;
pub mod snapshot;
pub mod tui;

use collect::Collector;
use history::Windows;
use snapshot::Link;

/// How long `--once` observes the stack before it prints.
pub const ONCE_OBSERVE: Duration = Duration::from_millis(1200);
/// How long `--once` waits for a first `diag/stats` sample before it gives up.
pub const ONCE_GIVE_UP: Duration = Duration::from_secs(2);
/// The screen's refresh period (and the drain's).
pub const REFRESH: Duration = Duration::from_millis(100);
/// Longest wait for a key between two looks at the pids: the monitor lets
/// go of the run's shared memory within this of sim-hardware's end.
pub const PASS: Duration = Duration::from_millis(20);

/// `stillwater top [--run DIR] [--once [--json]]`.
#[derive(Debug, Clone, clap::Args)]
pub struct TopArgs {
    /// The run directory of the running stack (its supervisor.json);
    /// default: the newest run registered in /tmp/stillwater-runs/ whose
    /// supervisor is alive.
    #[arg(long, value_name = "DIR")]
    pub run: Option<PathBuf>,
    /// Observe the stack for 1.2 s, print one snapshot and exit (0; 1 if
    /// no stack runs there or nothing arrives within 2 s).
    #[arg(long)]
    pub once: bool,
    /// With --once: print the snapshot as JSON on stdout.
    #[arg(long, requires = "once")]
    pub json: bool,
}

/// `stillwater top`: returns the exit code (1 with a message on stderr when
/// no stack runs or nothing arrives).
pub fn cmd_top(a: &TopArgs) -> anyhow::Result<i32> {
    // SIGTERM/SIGINT end the loops cleanly (the terminal restored, the
    // node dropped), also before the node (which installs it too) exists.
    runtime::shutdown::install();
    let dir = match run::locate(a.run.as_deref()) {
        Ok(d) => d,
        Err(msg) => return Ok(fail(&msg)),
    };
    if a.once {
        once(&dir, a.json)
    } else {
        interactive(&dir)
    }
}

fn fail(msg: &str) -> i32 {
    eprintln!("stillwater: top: {msg}");
    1
}

fn ns(d: Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}

/// Observes for [`ONCE_OBSERVE`] (longer, up to [`ONCE_GIVE_UP`], until a
/// first stats sample), then prints the snapshot.
fn once(dir: &Path, json: bool) -> anyhow::Result<i32> {
    let start = monotonic_ns();
    let mut c = match Collector::open(dir, start) {
        Ok(c) => c,
        Err(msg) => return Ok(fail(&msg)),
    };
    let now = loop {
        let now = monotonic_ns();
        c.poll(now);
        let seen = now.saturating_sub(start);
        if shutdown_requested() {
            return Ok(fail("interrupted"));
        }
        if seen >= ns(ONCE_OBSERVE) && c.has_stats() {
            break now;
        }
        if seen >= ns(ONCE_GIVE_UP) {
            let why = match c.link() {
                Link::Ended => "the run ended".to_string(),
                Link::Down => "the stack is down (restarting or ending)".to_string(),
                Link::Failed => format!(
                    "cannot subscribe to its services: {}",
                    c.error().unwrap_or("unknown error")
                ),
                Link::Starting | Link::Connected => format!(
                    "no diag/stats sample arrived within {:.0} s",
                    ONCE_GIVE_UP.as_secs_f64()
                ),
            };
            return Ok(fail(&format!(
                "nothing from the stack in {} (prefix {}): {why}",
                dir.display(),
                c.run().prefix
            )));
        }
        std::thread::sleep(PASS);
    };
    let snap = c.snapshot(now, Windows::observed(now.saturating_sub(c.started_ns())));
    c.release();
    if json {
        println!("{}", serde_json::to_string_pretty(&snap)?);
    } else {
        for l in tui::render_text(&snap, tui::WIDTH, tui::HEIGHT) {
            println!("{l}");
        }
    }
    Ok(0)
}

/// True for the keys that quit: q, Esc, Ctrl-C.
pub fn quits(k: &KeyEvent) -> bool {
    k.kind == KeyEventKind::Press
        && match k.code {
            KeyCode::Char('q') | KeyCode::Char('Q') | KeyCode::Esc => true,
            KeyCode::Char('c') => k.modifiers.contains(KeyModifiers::CONTROL),
            _ => false,
        }
}

/// The live screen until a quitting key (or SIGTERM).
fn interactive(dir: &Path) -> anyhow::Result<i32> {
    let start = monotonic_ns();
    let mut c = match Collector::open(dir, start) {
        Ok(c) => c,
        Err(msg) => return Ok(fail(&msg)),
    };
    let mut term = ratatui::try_init().context("cannot set up the terminal")?;
    let result = live(&mut term, &mut c);
    c.release();
    ratatui::restore();
    result
}

fn live(term: &mut ratatui::DefaultTerminal, c: &mut Collector) -> anyhow::Result<i32> {
    let mut next_draw = 0u64;
    loop {
        let now = monotonic_ns();
        c.check(now);
        if now >= next_draw {
            c.drain(now);
            let snap = c.snapshot(now, Windows::LIVE);
            term.draw(|f| tui::draw(f, &snap)).context("cannot draw")?;
            next_draw = now + ns(REFRESH);
        }
        if shutdown_requested() {
            return Ok(0);
        }
        if event::poll(PASS).context("cannot read the terminal")? {
            match event::read().context("cannot read the terminal")? {
                Event::Key(k) if quits(&k) => return Ok(0),
                Event::Resize(..) => next_draw = 0,
                _ => {}
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Debug, Parser)]
    struct Cli {
        #[command(flatten)]
        top: TopArgs,
    }

    #[test]
    fn arguments() {
        let a = Cli::try_parse_from(["top", "--once", "--json", "--run", "/tmp/r"])
            .unwrap()
            .top;
        assert!(a.once && a.json);
        assert_eq!(a.run.as_deref(), Some(Path::new("/tmp/r")));
        assert!(Cli::try_parse_from(["top", "--json"]).is_err());
        let a = Cli::try_parse_from(["top"]).unwrap().top;
        assert!(!a.once && !a.json && a.run.is_none());
    }

    #[test]
    fn quitting_keys() {
        let key = |code, modifiers| KeyEvent::new(code, modifiers);
        assert!(quits(&key(KeyCode::Char('q'), KeyModifiers::NONE)));
        assert!(quits(&key(KeyCode::Esc, KeyModifiers::NONE)));
        assert!(quits(&key(KeyCode::Char('c'), KeyModifiers::CONTROL)));
        assert!(!quits(&key(KeyCode::Char('c'), KeyModifiers::NONE)));
        assert!(!quits(&key(KeyCode::Char('x'), KeyModifiers::NONE)));
    }

    #[test]
    fn no_stack_is_exit_1() {
        let dir = std::env::temp_dir().join(format!("swtop_none_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let a = TopArgs {
            run: Some(dir.clone()),
            once: true,
            json: true,
        };
        // No supervisor.json.
        assert_eq!(cmd_top(&a).unwrap(), 1);
        // A supervisor.json whose supervisor is gone (pid 0 is refused, a
        // pid above pid_max never runs).
        std::fs::write(
            dir.join("supervisor.json"),
            r#"{"pid": 4294967295, "prefix": "sw4294967295_0_", "children": {}}"#,
        )
        .unwrap();
        assert_eq!(cmd_top(&a).unwrap(), 1);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
