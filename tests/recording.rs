//! The recording (`run.mcap`) read back as the field's tools read it, and
//! replayed: the files are opened with the `mcap` crate's own reader and
//! every message decoded from the schema text the file carries (a small
//! ros2msg/CDR decoder here, not the writer's code); their fields are
//! compared with the trace. Then `stillwater replay` of a lockstep and of
//! a real-time recording, a divergence found where it was put, a killed
//! recorder's files, and recordings that are cut, foreign or corrupt.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::Mutex;
use std::time::Duration;

use recorder::trace::read_trace;
use stillwater_tests::{bin, describe, fresh_dir, json, run_with_timeout, shm_left};

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

/// Every channel a recording declares: (topic, schema name, schema
/// encoding, message encoding, schema text).
struct FileChannels {
    channels: BTreeMap<String, (String, String, String, String)>,
    /// Messages by topic, in file order: (log time, data).
    messages: BTreeMap<String, Vec<(u64, Vec<u8>)>>,
    metadata: Vec<String>,
}

/// `path` read whole with the `mcap` crate (summary and all: a closed
/// file must be complete).
fn read_mcap(path: &Path) -> FileChannels {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let summary = mcap::Summary::read(&bytes)
        .unwrap_or_else(|e| panic!("{}: summary: {e}", path.display()))
        .unwrap_or_else(|| panic!("{}: no summary", path.display()));
    let mut channels = BTreeMap::new();
    for c in summary.channels.values() {
        let s = c.schema.as_ref().expect("every channel has a schema");
        channels.insert(
            c.topic.clone(),
            (
                s.name.clone(),
                s.encoding.clone(),
                c.message_encoding.clone(),
                String::from_utf8(s.data.to_vec()).expect("schema text"),
            ),
        );
    }
    let mut messages: BTreeMap<String, Vec<(u64, Vec<u8>)>> = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).expect("message stream") {
        let m = m.unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        messages
            .entry(m.channel.topic.clone())
            .or_default()
            .push((m.log_time, m.data.to_vec()));
    }
    let metadata = summary
        .metadata_indexes
        .iter()
        .map(|i| i.name.clone())
        .collect();
    FileChannels {
        channels,
        messages,
        metadata,
    }
}

/// A ros2msg schema (the main definition and its `MSG:` dependencies) as
/// each type's fields: (type, array length, name).
fn parse_schema(text: &str) -> BTreeMap<String, Vec<(String, usize, String)>> {
    let mut types = BTreeMap::new();
    let mut name = String::new();
    let mut fields = Vec::new();
    for line in text.lines() {
        if line.starts_with("====") {
            types.insert(std::mem::take(&mut name), std::mem::take(&mut fields));
            continue;
        }
        if let Some(n) = line.strip_prefix("MSG: ") {
            name = n.trim().to_string();
            continue;
        }
        let l = line.split('#').next().unwrap().trim();
        let mut it = l.split_whitespace();
        let (Some(ty), Some(field)) = (it.next(), it.next()) else {
            continue;
        };
        let (base, n) = match ty.split_once('[') {
            Some((b, k)) => (b.to_string(), k.trim_end_matches(']').parse().unwrap()),
            None => (ty.to_string(), 1),
        };
        fields.push((base, n, field.to_string()));
    }
    types.insert(name, fields);
    types
}

/// A CDR message decoded by its schema: every primitive as f64 under
/// `path.to.field`, arrays as several values.
fn decode_cdr(schema: &str, data: &[u8]) -> BTreeMap<String, Vec<f64>> {
    assert_eq!(&data[..2], &[0, 1], "CDR little endian");
    let types = parse_schema(schema);
    let mut out = BTreeMap::new();
    let mut off = 4usize;
    fn walk(
        types: &BTreeMap<String, Vec<(String, usize, String)>>,
        ty: &str,
        prefix: &str,
        data: &[u8],
        off: &mut usize,
        out: &mut BTreeMap<String, Vec<f64>>,
    ) {
        for (base, n, name) in &types[ty] {
            let size = match base.as_str() {
                "float64" | "uint64" => 8,
                "uint32" => 4,
                nested => {
                    walk(types, nested, &format!("{prefix}{name}."), data, off, out);
                    continue;
                }
            };
            let mut v = Vec::new();
            for _ in 0..*n {
                // CDR aligns from the end of the encapsulation header
                *off = 4 + (*off - 4).next_multiple_of(size);
                let b = &data[*off..*off + size];
                v.push(match base.as_str() {
                    "float64" => f64::from_le_bytes(b.try_into().unwrap()),
                    "uint64" => u64::from_le_bytes(b.try_into().unwrap()) as f64,
                    _ => f64::from(u32::from_le_bytes(b.try_into().unwrap())),
                });
                *off += size;
            }
            out.insert(format!("{prefix}{name}"), v);
        }
    }
    walk(&types, "", "", data, &mut off, &mut out);
    assert_eq!(off, data.len(), "the schema covers the message exactly");
    out
}

/// The `/log` messages of a file, as JSON text.
fn log_lines(f: &FileChannels) -> Vec<String> {
    f.messages
        .get("/log")
        .map(|v| {
            v.iter()
                .map(|(_, d)| String::from_utf8_lossy(d).into_owned())
                .collect()
        })
        .unwrap_or_default()
}

fn stillwater(args: &[&str], timeout_s: u64) -> Output {
    let mut cmd = Command::new(bin("stillwater"));
    cmd.args(args);
    run_with_timeout(&mut cmd, Duration::from_secs(timeout_s))
}

fn path(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

/// The degrees of a decoded field's element `i`.
fn deg(m: &BTreeMap<String, Vec<f64>>, field: &str, i: usize) -> f64 {
    m.get(field)
        .unwrap_or_else(|| panic!("no field {field} in {:?}", m.keys()))[i]
        .to_degrees()
}

/// The recording of `dir` against its trace: the channels and schemas a
/// reader expects, the decoded fields equal to the trace's columns.
fn check_against_trace(dir: &Path, cycles: usize) {
    let f = read_mcap(&dir.join("run.mcap"));
    for topic in [
        "/hw/raw",
        "/hw/truth",
        "/sense/sample",
        "/est/state",
        "/ctrl/torque",
        "/hw/winch-cmd",
        "/op/status",
        "/diag/stats",
    ] {
        let (name, senc, menc, _) = &f.channels[topic];
        assert!(name.starts_with("stillwater_msgs/msg/"), "{topic}: {name}");
        assert_eq!(
            (senc.as_str(), menc.as_str()),
            ("ros2msg", "cdr"),
            "{topic}"
        );
    }
    assert_eq!(f.channels["/log"].1, "jsonschema");
    for m in ["launch", "build", "machine", "clock", "run"] {
        assert!(
            f.metadata.iter().any(|x| x == m),
            "metadata {m}: {:?}",
            f.metadata
        );
    }
    // one message per cycle from the hardware
    assert_eq!(f.messages["/hw/raw"].len(), cycles, "raw");
    assert_eq!(f.messages["/hw/truth"].len(), cycles, "truth");
    let trace = read_trace(&dir.join("trace.csv")).expect("trace.csv");
    let schema = |t: &str| f.channels[t].3.clone();
    let by_cycle = |t: &str| -> BTreeMap<u64, BTreeMap<String, Vec<f64>>> {
        let s = schema(t);
        f.messages[t]
            .iter()
            .map(|(_, d)| {
                let m = decode_cdr(&s, d);
                (m["header.cycle"][0] as u64, m)
            })
            .collect()
    };
    let truth = by_cycle("/hw/truth");
    // A trace row is of the chain that served its cycle: the standby's
    // when the next cycle's truth carries FLAG_STANDBY_SERVES.
    let chain = |c: u64| -> Option<&str> {
        let next = truth.get(&(c + 1))?;
        let flags = next["header.flags"][0] as u32;
        Some(if flags & shared_types::FLAG_STANDBY_SERVES != 0 {
            "/b"
        } else {
            ""
        })
    };
    let mut est = BTreeMap::new();
    let mut cmd = BTreeMap::new();
    for b in ["", "/b"] {
        if f.messages.contains_key(&format!("{b}/est/state")) {
            est.insert(b, by_cycle(&format!("{b}/est/state")));
            cmd.insert(b, by_cycle(&format!("{b}/hw/winch-cmd")));
        }
    }
    let mut compared = 0;
    for row in &trace {
        let c = (row.t_s * 1000.0).round() as u64;
        // (the last cycle has no next truth to say)
        let Some(b) = chain(c) else { continue };
        let e = est.get(b).and_then(|m| m.get(&c));
        let w = cmd.get(b).and_then(|m| m.get(&c));
        let (Some(e), Some(t), Some(w)) = (e, truth.get(&c), w) else {
            panic!("cycle {c} of the trace ({b:?}) is not in the recording");
        };
        assert_eq!(deg(e, "theta_rad", 0), row.alpha_est_deg, "cycle {c}");
        assert_eq!(deg(e, "theta_rad", 2), row.gamma_est_deg, "cycle {c}");
        assert_eq!(
            deg(t, "theta_cam_s_rad", 1),
            row.cam_beta_s_deg,
            "cycle {c}"
        );
        assert_eq!(t["tension_n"][3], row.t4_n, "cycle {c}");
        assert!(w["tension_n"].iter().all(|x| (0.0..=200.0).contains(x)));
        compared += 1;
    }
    assert!(
        compared as f64 >= cycles as f64 * 0.95,
        "{compared} of {cycles}"
    );
}

#[test]
fn a_lockstep_recording_opens_as_ros2msg_cdr_and_equals_its_trace() {
    let out = fresh_dir("rec-sim").join("sim");
    let o = stillwater(&["sim", "--duration", "2", "--out", path(&out)], 120);
    assert!(o.status.success(), "{}", describe(&o));
    check_against_trace(&out, 2000);
}

#[test]
fn a_lockstep_recording_replays_bit_identical_and_a_changed_sample_is_found() {
    let base = fresh_dir("rec-replay-sim");
    let out = base.join("sim");
    let o = stillwater(&["sim", "--duration", "2", "--out", path(&out)], 120);
    assert!(o.status.success(), "{}", describe(&o));
    let o = stillwater(
        &["replay", path(&out), "--out", path(&base.join("r1"))],
        120,
    );
    assert!(o.status.success(), "{}", describe(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("identical for 2000 cycles"), "{text}");
    let r = json(&base.join("r1").join("replay.json"));
    assert_eq!(r["identical"], true);
    assert_eq!(r["services"]["est/state"]["compared"], 2000);

    // The same recording with one estimate changed by one bit: the replay
    // finds it at its cycle, in its field, and downstream.
    let rec = recorder::recording::read_dir(&out, &recorder::recording::Channel::ALL).unwrap();
    let tampered = base.join("tampered");
    std::fs::create_dir_all(&tampered).unwrap();
    let ctx: Vec<_> = rec.metadata.clone().into_iter().collect();
    let mut w = recorder::recording::RunWriter::create(
        &tampered,
        recorder::recording::WriteSettings::default(),
        ctx,
    )
    .unwrap();
    for h in &rec.heading {
        w.push(&h.sample, h.log_ns, h.publish_ns).unwrap();
    }
    for (k, r) in rec.raw.iter().enumerate() {
        w.push(&r.sample, r.log_ns, r.publish_ns).unwrap();
        w.push(&rec.sense[k].sample, r.log_ns, r.publish_ns)
            .unwrap();
        let mut e = rec.est[k].sample;
        if e.header.cycle == 1234 {
            e.theta[1] = f64::from_bits(e.theta[1].to_bits() ^ 1);
        }
        w.push(&e, r.log_ns, r.publish_ns).unwrap();
        w.push(&rec.torque[k].sample, r.log_ns, r.publish_ns)
            .unwrap();
        w.push(&rec.cmd[k].sample, r.log_ns, r.publish_ns).unwrap();
        w.push(&rec.truth[k].sample, r.log_ns, r.publish_ns)
            .unwrap();
    }
    w.finish().unwrap();
    let o = stillwater(
        &["replay", path(&tampered), "--out", path(&base.join("r2"))],
        120,
    );
    assert_eq!(o.status.code(), Some(1), "{}", describe(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("first divergence: cycle 1234") && text.contains("est/state, theta_rad[1]"),
        "{text}"
    );
    let r = json(&base.join("r2").join("replay.json"));
    assert_eq!(r["first"]["cycle"], 1234);
    assert_eq!(r["services"]["est/state"]["divergent"], 1);
    // the estimator computes from its own state, not the recorded sample:
    // only that one estimate differs; taking the estimator as recorded,
    // the controller computes from the changed one
    let o = stillwater(
        &[
            "replay",
            path(&tampered),
            "--replace",
            "sim-hardware,sensor,estimator",
            "--out",
            path(&base.join("r3")),
        ],
        120,
    );
    assert_eq!(o.status.code(), Some(1), "{}", describe(&o));
    let r = json(&base.join("r3").join("replay.json"));
    assert_eq!(r["first"]["cycle"], 1234, "{r}");
    assert_eq!(r["first"]["service"], "ctrl/torque", "{r}");
}

#[test]
fn bad_recordings_are_refused_naming_the_file_and_the_place() {
    let base = fresh_dir("rec-bad");
    let out = base.join("sim");
    let o = stillwater(&["sim", "--duration", "2", "--out", path(&out)], 120);
    assert!(o.status.success(), "{}", describe(&o));
    let bytes = std::fs::read(out.join("run.mcap")).unwrap();
    let case = |tag: &str, data: &[u8], want: &str| {
        let d = base.join(tag);
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join("run.mcap"), data).unwrap();
        let o = stillwater(&["replay", path(&d), "--out", path(&d.join("out"))], 60);
        assert_eq!(o.status.code(), Some(2), "{tag}: {}", describe(&o));
        let err = String::from_utf8_lossy(&o.stderr);
        // `want`: one of its `|`-separated alternatives
        assert!(
            err.contains("run.mcap") && want.split('|').any(|w| err.contains(w)),
            "{tag}: {err}"
        );
        assert!(!err.contains("panicked"), "{tag}: {err}");
    };
    case(
        "cut",
        &bytes[..bytes.len() / 2],
        "ended in the middle of a record",
    );
    case("cut", &bytes[..bytes.len() / 2], " bytes");
    let mut corrupt = bytes.clone();
    let mid = corrupt.len() / 3;
    for b in &mut corrupt[mid..mid + 256] {
        *b ^= 0x5a;
    }
    // (where the damage lands decides which check sees it first: the
    // chunk's decompression or its CRC)
    case(
        "corrupt",
        &corrupt,
        "Chunk CRC failed|Data corruption detected",
    );
    case("foreign", b"t_s,alpha_deg\n0.0,0.0\n", "not an MCAP file");
    // the replay's own recording never replaces the one it replays
    let o = stillwater(&["replay", path(&out), "--out", path(&out)], 60);
    assert_eq!(o.status.code(), Some(2), "{}", describe(&o));
    assert!(out.join("run.mcap").exists());
    case("empty", b"", "not an MCAP file");
    // the report still reads a cut recording, and says so
    let d = base.join("cut");
    std::fs::copy(out.join("launch.toml"), d.join("launch.toml")).unwrap();
    std::fs::write(d.join("metrics.json"), "{}").unwrap();
    let o = stillwater(&["report", path(&d)], 60);
    assert!(o.status.success(), "{}", describe(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("not read whole"), "{text}");
}

/// `stillwater run` of `secs` with ideal sensors and `faults`.
fn run_stack(tag: &str, secs: u32, faults: &[&str]) -> PathBuf {
    let out = fresh_dir(tag).join("run");
    let mut args = vec![
        "run".to_string(),
        "--duration".into(),
        secs.to_string(),
        "--set".into(),
        "sensors.ideal=true".into(),
        "--no-plots".into(),
    ];
    for f in faults {
        args.push("--fault".into());
        args.push(f.to_string());
    }
    args.push("--out".into());
    args.push(path(&out).into());
    let a: Vec<&str> = args.iter().map(String::as_str).collect();
    let o = stillwater(&a, u64::from(secs) + 90);
    assert!(o.status.success(), "{}", describe(&o));
    let r = json(&out.join("report.json"));
    let prefix = r["prefix"].as_str().unwrap_or("").to_string();
    assert!(shm_left(&prefix).is_empty(), "{:?}", shm_left(&prefix));
    out
}

#[test]
fn a_real_time_recording_equals_its_trace_and_replays_bit_identical() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let out = run_stack("rec-stack", 4, &[]);
    check_against_trace(&out, 4000);
    let f = read_mcap(&out.join("run.mcap"));
    // the processes' log lines
    let logs = log_lines(&f);
    for p in ["sim-hardware", "estimator", "recorder"] {
        assert!(
            logs.iter()
                .any(|l| l.contains(&format!("\"name\":\"{p}\""))),
            "{p}: {logs:?}"
        );
    }
    let replayed = out.with_file_name("replay");
    let o = stillwater(&["replay", path(&out), "--out", path(&replayed)], 120);
    assert!(o.status.success(), "{}", describe(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("identical for 4000 cycles"), "{text}");
    // the report works from the recording alone
    std::fs::remove_file(out.join("trace.csv")).unwrap();
    let o = stillwater(&["report", path(&out)], 60);
    assert!(o.status.success(), "{}", describe(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("tracking"));
}

/// A stall of the primary chain's allocator (3 ms: short of the lag
/// watch's hang) fails the drives over to the standby chain; until the
/// handback the primary's controller tracks the standby's, from the
/// standby's surfaces (`/b/ctrl/torque`). The replay takes the surfaces
/// its process read and stays identical.
#[test]
fn a_failover_to_the_standby_replays_bit_identical() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let out = run_stack("rec-failover", 4, &["stop allocator @2s for 3ms"]);
    let r = json(&out.join("report.json"));
    let red = &r["redundancy"];
    assert!(red["failovers"].as_u64() >= Some(1), "{red}");
    let c = json(&out.join("controller.counters.json"));
    assert!(
        c["stage"]["tracked_peer_cycles"].as_u64() > Some(0),
        "{}",
        c["stage"]
    );
    let replayed = out.with_file_name("replay");
    let o = stillwater(&["replay", path(&out), "--out", path(&replayed)], 120);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success() && text.contains("identical for 4000 cycles"),
        "{}",
        describe(&o)
    );
}

#[test]
fn a_killed_recorder_leaves_complete_files_and_a_restart_is_named_by_replay() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let out = run_stack(
        "rec-kill",
        5,
        &["kill recorder @2s", "kill estimator @3.5s"],
    );
    // the killed recorder's file, rewritten whole by its successor, and
    // the successor's own: each complete on its own
    let first = read_mcap(&out.join("run-0001.mcap"));
    let second = read_mcap(&out.join("run.mcap"));
    let cycles = |f: &FileChannels| -> Vec<u64> {
        let s = &f.channels["/hw/raw"].3;
        f.messages["/hw/raw"]
            .iter()
            .map(|(_, d)| decode_cdr(s, d)["header.cycle"][0] as u64)
            .collect()
    };
    let (a, b) = (cycles(&first), cycles(&second));
    // the supervisor's lines (the faults it injected, the restarts) and
    // the restart the recorder saw in the samples, on /log
    let logs = log_lines(&second);
    let has = |name: &str, text: &str| {
        logs.iter()
            .any(|l| l.contains(&format!("\"name\":\"{name}\"")) && l.contains(text))
    };
    assert!(has("supervisor", "kill estimator"), "{logs:?}");
    assert!(has("estimator", "new epoch"), "{logs:?}");
    assert!(log_lines(&first)
        .iter()
        .any(|l| l.contains("the recording was cut here")));
    assert!(
        a.first() == Some(&0) && *a.last().unwrap() < 2100,
        "{:?}",
        a.last()
    );
    assert!(
        *b.first().unwrap() > 1000 && *b.last().unwrap() == 4999,
        "{:?}",
        b.first()
    );
    // what the killed recorder lost: at most its flush interval (1 s) and
    // the time its restart took
    let lost = b.first().unwrap().saturating_sub(*a.last().unwrap());
    assert!(lost <= 1300, "{lost} cycles lost");
    // the replay goes across the files, names the gap and the
    // estimator's restart, and puts the first divergence after the gap
    let replayed = out.with_file_name("replay");
    let o = stillwater(&["replay", path(&out), "--out", path(&replayed)], 120);
    assert!(matches!(o.status.code(), Some(0 | 1)), "{}", describe(&o));
    let r = json(&replayed.join("replay.json"));
    let restarts = r["restarts"].as_array().unwrap();
    assert!(
        restarts.iter().any(|x| x["process"] == "estimator"),
        "{}",
        describe(&o)
    );
    let gaps = r["gaps"].as_array().unwrap();
    assert_eq!(gaps.len(), 1, "{}", describe(&o));
    assert_eq!(gaps[0]["from_cycle"], a.last().unwrap() + 1);
    if o.status.code() == Some(1) {
        let d = &r["first"];
        assert!(d["cycle"].as_u64().unwrap() > *a.last().unwrap(), "{d}");
        assert!(
            !d["after_gap"].is_null() || !d["after_restart"].is_null(),
            "{d}"
        );
    }
}
