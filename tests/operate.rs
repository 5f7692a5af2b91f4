//! The real stack run until stopped, operated as a crew would
//! (`docs/operating.md`): started the way the systemd unit starts it,
//! pointed with `stillwater cmd` (world-hold targets, a carrier-hold, park
//! and unpark, each followed in the trace), refused commands of every kind
//! (through the CLI, and crafted ones through the same client) changing
//! nothing, a killed controller coming back in the operator's mode,
//! `stillwater top --once --json` and the TUI in a pseudo-terminal
//! reporting the stack, and SIGTERM ending it with exit 0,
//! a report with every answered command and nothing left in /dev/shm.
//!
//! The binaries are not built by `cargo test`: build them first with
//! `cargo build --release --workspace --bins`.

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use launch_supervisor::operator::{running_prefix, Client};
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use recorder::trace::TraceRow;
use shared_types::{OpMode, Refusal};
use stillwater_tests::{bin, fresh_dir, json, run_with_timeout, shm_left, spawn_run, wait_for};

const T: Duration = Duration::from_secs(20);

/// `stillwater cmd --run DIR ARGS`: exit code, stdout, stderr.
fn cmd(run: &Path, args: &[&str]) -> (i32, String, String) {
    let out = run_with_timeout(
        Command::new(bin("stillwater"))
            .arg("cmd")
            .arg("--run")
            .arg(run)
            .args(args),
        T,
    );
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// `stillwater cmd --json status`: the answer.
fn status(run: &Path) -> serde_json::Value {
    let (code, out, err) = cmd(run, &["--json", "status"]);
    assert_eq!(code, 0, "status: {err}");
    serde_json::from_str(out.trim()).expect("status JSON")
}

/// The trace rows recorded so far (the current segment; the recorder is
/// writing it, so the last line may be cut short: it is left out).
fn rows(run: &Path) -> Vec<TraceRow> {
    let text = std::fs::read_to_string(run.join("trace.csv")).unwrap_or_default();
    let complete = text.rfind('\n').map_or("", |i| &text[..i]);
    complete
        .lines()
        .skip(1)
        .filter_map(|l| TraceRow::parse_csv(l).ok())
        .collect()
}

/// Waits until the true attitude relative to {O} (`carrier`) or the
/// camera in {S} is within `tol` of `deg` on every axis for 30 rows (0.3 s
/// of the decimated trace) from `after_s` on; the time it first was.
fn follow(run: &Path, deg: [f64; 3], tol: f64, carrier: bool, after_s: f64) -> f64 {
    wait_for(&format!("the platform at {deg:?}"), T, || {
        let r = rows(run);
        let within = |x: &&TraceRow| {
            let a = if carrier {
                x.actual()
            } else {
                x.camera_world()
            };
            (0..3).all(|i| (a[i] - deg[i]).abs() <= tol)
        };
        let late: Vec<&TraceRow> = r.iter().filter(|x| x.t_s >= after_s).collect();
        late.windows(30)
            .find(|w| w.iter().all(within))
            .map(|w| w[0].t_s)
    })
}

fn now_s(run: &Path) -> f64 {
    rows(run).last().map_or(0.0, |r| r.t_s)
}

#[test]
fn an_operator_starts_points_watches_and_stops_the_platform() {
    let dir = fresh_dir("operate");
    // as the systemd unit of docs/operating.md starts it
    let (mut guard, run) = spawn_run(&dir, &["--until-stopped", "--no-plots"]);
    let prefix = stillwater_tests::run_prefix(&run);
    assert_eq!(running_prefix(&run).ok().as_deref(), Some(prefix.as_str()));
    wait_for("the first answer", T, || {
        let (code, _, _) = cmd(&run, &["status"]);
        (code == 0).then_some(())
    });
    let s = status(&run);
    assert_eq!(s["state"], "world-hold");
    assert_eq!(s["target_deg"], serde_json::json!([0.0, 0.0, 0.0]));

    // world-hold targets, each followed by the camera in {S}
    let (code, out, err) = cmd(&run, &["world-hold", "--deg", "2,-1,6"]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(out.contains("accepted: world-hold"), "{out}");
    follow(&run, [2.0, -1.0, 6.0], 0.5, false, now_s(&run));
    let (code, _, err) = cmd(&run, &["world-hold", "--deg", "0,3,-4", "--slew", "10"]);
    assert_eq!(code, 0, "{err}");
    follow(&run, [0.0, 3.0, -4.0], 0.5, false, now_s(&run));

    // refused through the CLI, each with its reason, nothing changed
    let before = status(&run);
    for (args, reason) in [
        (&["world-hold", "--deg", "0,0,60"][..], "unreachable"),
        (&["carrier-hold", "--deg", "nan,0,0"][..], "non-finite"),
        (&["carrier-hold", "--deg", "0,0,200"][..], "out-of-range"),
        (
            &["world-hold", "--deg", "1,1,1", "--slew", "500"][..],
            "out-of-range",
        ),
        (&["unpark"][..], "not-parked"),
    ] {
        let (code, out, err) = cmd(&run, args);
        assert_eq!(code, 3, "{args:?}: {out}{err}");
        assert!(err.contains(reason), "{args:?}: {err}");
    }
    // crafted: unknown mode, stale stamp, a replayed sequence number
    let mut client = Client::open(&prefix).expect("client");
    let unknown = Client::command(77, [0.0; 3], 0.0);
    let a = client
        .send(&unknown, Duration::from_secs(2))
        .expect("answer");
    assert_eq!(a.reason, Refusal::UnknownMode as u32);
    let mut stale = Client::command(OpMode::CarrierHold as u32, [0.0; 3], 0.0);
    stale.header.stamp_ns -= 5_000_000_000;
    let a = client.send(&stale, Duration::from_secs(2)).expect("answer");
    assert_eq!(a.reason, Refusal::Stale as u32);
    let ask = Client::command(OpMode::Status as u32, [0.0; 3], 0.0);
    let a = client.send(&ask, Duration::from_secs(2)).expect("answer");
    assert_eq!(a.accepted, 1);
    let mut replay = Client::command(OpMode::CarrierHold as u32, [0.0; 3], 0.0);
    replay.header.seq = ask.header.seq;
    let a = client
        .send(&replay, Duration::from_secs(2))
        .expect("answer");
    assert_eq!(a.reason, Refusal::Replayed as u32);
    drop(client);
    let after = status(&run);
    for k in ["state", "target_deg", "slew_deg_s"] {
        assert_eq!(before[k], after[k], "{k} changed by a refused command");
    }
    // garbage on the wire: the bad usage never reaches the stack
    let (code, _, _) = cmd(&run, &["world-hold", "--deg", "1,2"]);
    assert_eq!(code, 2);

    // carrier-hold, followed relative to the catamaran
    let (code, _, err) = cmd(&run, &["carrier-hold", "--deg", "1,2,-5"]);
    assert_eq!(code, 0, "{err}");
    follow(&run, [1.0, 2.0, -5.0], 0.3, true, now_s(&run));

    // a killed controller comes back in the operator's mode, at its target
    let epoch =
        |run: &Path| json(&run.join("supervisor.json"))["children"]["controller"]["epoch"].clone();
    let before_kill = epoch(&run);
    let inject = run_with_timeout(
        Command::new(bin("stillwater"))
            .args(["inject", "controller", "--signal", "KILL", "--run"])
            .arg(&run),
        T,
    );
    assert!(
        inject.status.success(),
        "{}",
        String::from_utf8_lossy(&inject.stderr)
    );
    wait_for("the controller's restart", T, || {
        (epoch(&run) != before_kill && status(&run)["cycle"].as_u64().unwrap_or(0) > 0)
            .then_some(())
    });
    let s = status(&run);
    assert_eq!(s["state"], "carrier-hold", "{s}");
    let t = s["target_deg"].as_array().unwrap();
    assert!((t[2].as_f64().unwrap() + 5.0).abs() < 1e-9, "{s}");
    follow(&run, [1.0, 2.0, -5.0], 0.3, true, now_s(&run));

    // what the monitor sees (a stall of the whole host brakes the drives
    // for a moment by design: the snapshot is taken again until it shows
    // them released, within T)
    let snap = wait_for("top to show the drives released", T, || {
        let top = run_with_timeout(
            Command::new(bin("stillwater"))
                .args(["top", "--once", "--json", "--run"])
                .arg(&run),
            T,
        );
        assert!(
            top.status.success(),
            "{}",
            String::from_utf8_lossy(&top.stderr)
        );
        let snap: serde_json::Value = serde_json::from_slice(&top.stdout).expect("top JSON");
        (snap["platform"]["braked"] == false).then_some(snap)
    });
    let names: Vec<&str> = snap["processes"]
        .as_array()
        .expect("processes")
        .iter()
        .filter_map(|p| p["name"].as_str())
        .collect();
    for n in [
        "sim-hardware",
        "sensor",
        "estimator",
        "controller",
        "allocator",
        "recorder",
    ] {
        assert!(names.contains(&n), "top lists no {n}: {names:?}");
    }
    for p in snap["processes"].as_array().unwrap() {
        if p["name"] != "recorder" {
            let hz = p["cycle_rate_hz"].as_f64().unwrap_or(0.0);
            assert!(hz > 500.0, "{}: {hz} Hz", p["name"]);
        }
    }
    assert_eq!(snap["platform"]["status"]["mode"], "carrier-hold");
    assert_eq!(snap["platform"]["braked"], false);

    // park: at stow, braked; a target waits; unpark: back to carrier-hold
    let (code, _, err) = cmd(&run, &["park"]);
    assert_eq!(code, 0, "{err}");
    wait_for("parked", T, || {
        (status(&run)["state"] == "parked").then_some(())
    });
    let t_parked = now_s(&run);
    wait_for("the brake in the trace", T, || {
        rows(&run)
            .iter()
            .rev()
            .find(|r| r.t_s >= t_parked)
            .filter(|r| r.flags & shared_types::FLAG_BRAKED != 0)
            .map(|_| ())
    });
    let at = rows(&run).last().unwrap().actual();
    assert!(at.iter().all(|x| x.abs() < 0.3), "parked at {at:?}");
    let (code, _, err) = cmd(&run, &["world-hold", "--deg", "0,0,0"]);
    assert_eq!(code, 3);
    assert!(err.contains("parked"), "{err}");
    let (code, _, err) = cmd(&run, &["unpark"]);
    assert_eq!(code, 0, "{err}");
    follow(&run, [1.0, 2.0, -5.0], 0.3, true, now_s(&run));
    assert_eq!(status(&run)["state"], "carrier-hold");

    // the TUI, drawn in a pseudo-terminal of 80×24
    let screen = tui_screen(&run);
    for n in [
        "sim-hardware",
        "estimator",
        "controller",
        "allocator",
        "carrier-hold",
    ] {
        assert!(screen.contains(n), "the TUI shows no {n}:\n{screen}");
    }

    // stopped the way systemd stops it: SIGTERM, within TimeoutStopSec
    let sup = json(&run.join("supervisor.json"))["pid"].as_u64().unwrap() as i32;
    let t0 = Instant::now();
    kill(Pid::from_raw(sup), Signal::SIGTERM).expect("SIGTERM");
    let st = guard.wait_timeout(Duration::from_secs(30));
    println!("stopped in {:.2} s", t0.elapsed().as_secs_f64());
    assert_eq!(st.code(), Some(0), "exit after SIGTERM");
    let report = json(&run.join("report.json"));
    assert_eq!(report["until_stopped"], true);
    let ops = report["operator"].as_array().expect("operator");
    let accepted = ops.iter().filter(|o| o["accepted"] == true).count();
    let refused = ops.iter().filter(|o| o["accepted"] == false).count();
    assert!(
        accepted >= 8 && refused >= 9,
        "{accepted} accepted, {refused} refused"
    );
    assert!(ops
        .iter()
        .all(|o| o["issuer_pid"].as_u64().unwrap_or(0) > 0));
    for p in report["processes"].as_object().unwrap().values() {
        assert_eq!(p["code"], 0, "{p}");
    }
    // the per-interval figures: at least the last interval, every process
    let iv = std::fs::read_to_string(run.join("intervals.jsonl")).expect("intervals.jsonl");
    let last: serde_json::Value = serde_json::from_str(iv.lines().last().unwrap()).unwrap();
    assert!(
        last["processes"]["controller"]["total_cycles"]
            .as_u64()
            .unwrap()
            > 1000,
        "{last}"
    );
    assert!(shm_left(&prefix).is_empty(), "{:?}", shm_left(&prefix));
}

/// What `stillwater top` draws in a pseudo-terminal of 80×24 in about 1.5 s
/// (then `q`), as text.
fn tui_screen(run: &Path) -> String {
    use std::io::{Read, Write};
    use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
    let ws = nix::pty::Winsize {
        ws_row: 24,
        ws_col: 80,
        ws_xpixel: 0,
        ws_ypixel: 0,
    };
    let pty = nix::pty::openpty(Some(&ws), None).expect("openpty");
    let slave = |fd: &OwnedFd| fd.try_clone().expect("dup");
    let mut child = Command::new(bin("stillwater"))
        .args(["top", "--run"])
        .arg(run)
        .env("TERM", "xterm")
        .stdin(slave(&pty.slave))
        .stdout(slave(&pty.slave))
        .stderr(slave(&pty.slave))
        .spawn()
        .expect("spawn top");
    drop(pty.slave);
    let fd = pty.master.as_raw_fd();
    // non-blocking reads of the master side
    unsafe {
        let flags = libc::fcntl(fd, libc::F_GETFL);
        libc::fcntl(fd, libc::F_SETFL, flags | libc::O_NONBLOCK);
    }
    let mut master = unsafe { std::fs::File::from_raw_fd(libc::dup(fd)) };
    let mut seen = Vec::new();
    let t0 = Instant::now();
    let mut buf = [0u8; 8192];
    while t0.elapsed() < Duration::from_millis(1500) {
        match master.read(&mut buf) {
            Ok(n) if n > 0 => seen.extend_from_slice(&buf[..n]),
            _ => std::thread::sleep(Duration::from_millis(20)),
        }
    }
    let _ = master.write_all(b"q");
    let quit = wait_for("top to quit on q", Duration::from_secs(5), || {
        child.try_wait().ok().flatten()
    });
    assert!(quit.success(), "top exited with {quit}");
    while let Ok(n) = master.read(&mut buf) {
        if n == 0 {
            break;
        }
        seen.extend_from_slice(&buf[..n]);
    }
    String::from_utf8_lossy(&seen).into_owned()
}

/// The resident memory of `pid` (kB), from /proc.
fn rss_kb(pid: u64) -> Option<u64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    s.lines()
        .find(|l| l.starts_with("VmRSS:"))?
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()
}

/// Every child's pid from `supervisor.json`.
fn child_pids(run: &Path) -> Vec<(String, u64)> {
    let v = json(&run.join("supervisor.json"));
    v["children"]
        .as_object()
        .map(|m| {
            m.iter()
                .filter_map(|(k, c)| Some((k.clone(), c["pid"].as_u64()?)))
                .collect()
        })
        .unwrap_or_default()
}

/// The short version of a long run, in its own process group, stopped by
/// SIGTERM to the whole group (systemd's default `KillMode=control-group`):
/// the trace rotates and forgets its oldest segment, no process's memory
/// grows, and the stop is clean (exit 0, no fault, nothing in /dev/shm).
#[test]
fn a_long_run_stays_bounded_and_a_sigterm_to_the_group_stops_it_cleanly() {
    use std::os::unix::process::CommandExt;
    let dir = fresh_dir("operate-long");
    let run = dir.join("run");
    let log = |n: &str| std::fs::File::create(dir.join(n)).expect("log");
    let child = Command::new(bin("stillwater"))
        .args(["run", "--until-stopped", "--no-plots"])
        .args([
            "--set",
            "run.trace_segment_s=10",
            "--set",
            "run.trace_segments_kept=1",
        ])
        .args([
            "--set",
            "run.trace_decimation=1",
            "--set",
            "run.stats_interval_s=5",
        ])
        .arg("--out")
        .arg(&run)
        .process_group(0)
        .stdin(std::process::Stdio::null())
        .stdout(log("stdout.txt"))
        .stderr(log("stderr.txt"))
        .spawn()
        .expect("spawn");
    let pgid = child.id() as i32;
    let mut guard = stillwater_tests::ChildGuard::new(child, Some(run.clone()));
    let prefix = stillwater_tests::run_prefix(&run);
    wait_for("the first answer", T, || {
        (cmd(&run, &["status"]).0 == 0).then_some(())
    });
    std::thread::sleep(Duration::from_secs(3));
    let early: Vec<(String, u64, u64)> = child_pids(&run)
        .into_iter()
        .filter_map(|(n, p)| Some((n, p, rss_kb(p)?)))
        .collect();
    // every process of the default launch file (the standby chain's too)
    let want =
        launch_report::report::processes_run(&launch_config::LaunchConfig::default().redundancy)
            .len();
    assert_eq!(early.len(), want, "{early:?}");
    // each named after its process, a chain's twins apart
    for (name, pid, _) in &early {
        let comm = std::fs::read_to_string(format!("/proc/{pid}/comm")).expect("comm");
        let want: String = format!("sw-{name}").chars().take(15).collect();
        assert_eq!(comm.trim_end(), want, "{name}'s process name");
    }
    // two rotations at full rate: trace-0002.csv kept, trace-0001.csv gone
    wait_for("the second rotation", Duration::from_secs(40), || {
        run.join("trace-0002.csv").exists().then_some(())
    });
    std::thread::sleep(Duration::from_secs(1));
    assert!(
        !run.join("trace-0001.csv").exists(),
        "the oldest segment is kept"
    );
    let seg = recorder::trace::read_trace(&run.join("trace-0002.csv")).expect("segment");
    assert_eq!(seg.len(), 10_000, "a segment of 10 s at 1 kHz");
    // (a process restarted meanwhile, after a stall of the host, is a new
    // process: it is left out)
    let mut compared = 0;
    for (name, pid, kb) in &early {
        let Some(now) = rss_kb(*pid) else {
            println!("{name}: restarted meanwhile");
            continue;
        };
        println!("{name}: RSS {kb} kB -> {now} kB");
        assert!(now <= kb + 1024, "{name}: RSS grew from {kb} to {now} kB");
        compared += 1;
    }
    assert!(compared >= 4, "only {compared} processes ran through");
    let restarts_before: u64 = json(&run.join("supervisor.json"))["children"]
        .as_object()
        .map_or(0, |m| {
            m.values().filter_map(|c| c["restarts"].as_u64()).sum()
        });
    kill(Pid::from_raw(-pgid), Signal::SIGTERM).expect("SIGTERM to the group");
    let st = guard.wait_timeout(Duration::from_secs(30));
    assert_eq!(st.code(), Some(0), "exit after SIGTERM to the group");
    // the stop is no fault: the faults are those before it
    let report = json(&run.join("report.json"));
    let faults = report["faults"].as_array().map_or(0, Vec::len) as u64;
    assert_eq!(faults, restarts_before, "{}", report["faults"]);
    let iv = std::fs::read_to_string(run.join("intervals.jsonl")).expect("intervals");
    assert!(iv.lines().count() >= 4, "{iv}");
    assert!(shm_left(&prefix).is_empty(), "{:?}", shm_left(&prefix));
}
