//! Stats publishing and histogram files.

mod common;

use std::time::Duration;

use common::{unique_prefix, with_timeout};
use runtime::clock::monotonic_ns;
use runtime::ipc::IpcNode;
use runtime::stats::{Counters, StatsPublisher};
use runtime::timing::StageTimers;
use shared_types::services::DIAG_STATS;
use shared_types::topology;
use shared_types::Stats;

#[test]
fn stats_sample_reaches_a_subscriber() {
    let prefix = unique_prefix();
    let _left = common::Leftovers(prefix.clone());
    let p = prefix.clone();
    let got = with_timeout(Duration::from_secs(10), move || {
        let node = IpcNode::new("test_stats", Some(&p)).expect("node");
        let input = node.input::<Stats>(DIAG_STATS).expect("input");
        let mut stats =
            StatsPublisher::new(&node, topology::process(topology::CONTROLLER).unwrap())
                .expect("stats");
        let mut timers = StageTimers::new().expect("timers");
        for us in 1..=100 {
            timers.record(StageTimers::COMPUTE, us * 1000);
        }
        let counters = Counters {
            cycles: 100,
            rejected: 1,
            lost: 2,
            deadline_misses: 3,
        };
        let now = monotonic_ns();
        assert!(stats
            .publish_if_due(&counters, &timers, now)
            .expect("publish"));
        assert!(!stats
            .publish_if_due(&counters, &timers, now + 1_000)
            .expect("publish"));
        stats
            .publish(&counters, &timers, now + 2_000)
            .expect("publish");
        input.drain_latest().expect("drain")
    });
    let s = got.expect("a stats sample");
    assert_eq!(
        topology::by_code(s.process).map(|p| p.name),
        Some(topology::CONTROLLER)
    );
    assert_eq!(s.pid, std::process::id());
    assert_eq!(
        (s.cycles, s.rejected, s.lost, s.deadline_misses),
        (100, 1, 2, 3)
    );
    assert_eq!(s.heartbeat, 2);
    assert_eq!(s.header.seq, 1);
    assert!(
        (99_000..=100_100).contains(&s.compute_p99_ns),
        "{}",
        s.compute_p99_ns
    );
    assert!(
        (100_000..=100_100).contains(&s.compute_max_ns),
        "{}",
        s.compute_max_ns
    );
    common::clean_up(&prefix);
}

#[test]
fn histogram_files_parse() {
    let dir = std::env::temp_dir().join(format!("swtest_hist_{}", std::process::id()));
    let mut t = StageTimers::new().expect("timers");
    let e2e = t.add("e2e_latency").expect("add");
    for i in 0..10_000u64 {
        t.record(StageTimers::INPUT_AGE, 10_000 + (i % 100) * 100); // 10..20 µs
        t.record(e2e, 50_000 + i);
    }
    let files = t.write_histograms(&dir, "controller").expect("write");
    assert_eq!(files.len(), 6);

    // JSON summary, in µs: the known percentiles of the values fed, within
    // the histogram's precision (SIGFIG significant digits). input_age: 100
    // values 10.0, 10.1, ..., 19.9 µs, 100 times each; e2e_latency: 10 000
    // values 50.000, 50.001, ..., 59.999 µs.
    let json: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.join("controller.hist.json")).expect("read json"),
    )
    .expect("parse json");
    let precision = 10f64.powi(-i32::from(runtime::timing::SIGFIG));
    let near = |hist: &str, k: &str, want: f64| {
        let v = json[hist][k]
            .as_f64()
            .unwrap_or_else(|| panic!("{hist}.{k}"));
        assert!(
            (v - want).abs() <= want * precision,
            "{hist}.{k} = {v} µs, known {want} µs"
        );
    };
    assert_eq!(json["input_age"]["count"], 10_000);
    for (k, want) in [
        ("p50", 14.9),
        ("p99", 19.8),
        ("p999", 19.9),
        ("p9999", 19.9),
        ("max", 19.9),
        ("mean", 14.95),
    ] {
        near("input_age", k, want);
    }
    assert_eq!(json["e2e_latency"]["count"], 10_000);
    for (k, want) in [
        ("p50", 54.999),
        ("p99", 59.899),
        ("p999", 59.989),
        ("p9999", 59.998),
        ("max", 59.999),
        ("mean", 54.9995),
    ] {
        near("e2e_latency", k, want);
    }
    assert_eq!(json["compute"]["count"], 0);

    // .hgrm: header, rows of 3 or 4 numbers with rising value and
    // percentile, the footer with the total count.
    let text = std::fs::read_to_string(dir.join("controller.input_age.hgrm")).expect("read hgrm");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("header").split_whitespace().collect();
    assert_eq!(
        header,
        ["Value", "Percentile", "TotalCount", "1/(1-Percentile)"]
    );
    let mut rows = 0;
    let (mut last_v, mut last_q, mut last_n) = (0.0f64, 0.0f64, 0u64);
    let mut total = None;
    for line in lines {
        if line.trim().is_empty() {
            continue;
        }
        if let Some(rest) = line.strip_prefix("#[Max") {
            total = rest
                .rsplit('=')
                .next()
                .and_then(|v| v.trim().trim_end_matches(']').trim().parse::<u64>().ok());
            continue;
        }
        if line.starts_with("#[") {
            continue;
        }
        let f: Vec<&str> = line.split_whitespace().collect();
        assert!(f.len() == 3 || f.len() == 4, "{line}");
        let v: f64 = f[0].parse().expect("value");
        let q: f64 = f[1].parse().expect("percentile");
        let n: u64 = f[2].parse().expect("count");
        assert!(v >= last_v && q >= last_q && n >= last_n, "{line}");
        (last_v, last_q, last_n) = (v, q, n);
        rows += 1;
    }
    assert!(rows > 10);
    assert_eq!(last_q, 1.0);
    assert_eq!(last_n, 10_000);
    assert_eq!(total, Some(10_000));
    let empty = std::fs::read_to_string(dir.join("controller.compute.hgrm")).expect("read empty");
    assert!(empty.contains("Total count    =            0"));
    std::fs::remove_dir_all(&dir).expect("cleanup");
}
