//! The hot-standby chain on the real stack (`[redundancy] standby = true`):
//! a stage of either chain killed or hung costs the camera no brake, the
//! drives fail over to the other chain within two cycles, the failed one
//! restarts and the primary leads again; the same stage killed in both
//! chains at once brakes the drives as without the standby. Behaviour
//! only: no latency is asserted.

use std::path::Path;
use std::sync::Mutex;

use stillwater_tests::{describe, fault_trace, json, run_ideal};

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

/// The bound of a failover's excursion, the crew's: a fault of one chain
/// does not show in the shot. Measured here 0.009–0.012° for every stage
/// killed or hung, the run's own tracking error with ideal sensors.
const EXCURSION_FAILOVER_DEG: f64 = 0.05;

const STANDBY: &str = "redundancy.standby=true";

/// The hardware's counters of a run.
fn hardware_counters(out: &Path) -> serde_json::Value {
    json(&out.join("sim-hardware.counters.json"))
}

/// Every restart of the report is `want`'s (one each) or none.
fn only_restarted(r: &serde_json::Value, want: &[&str]) {
    let restarts = r["restarts"].as_object().expect("restarts");
    assert_eq!(
        restarts.len(),
        10,
        "every process of both chains: {restarts:?}"
    );
    for (p, n) in restarts {
        let expected = u64::from(want.contains(&p.as_str()));
        assert_eq!(n.as_u64(), Some(expected), "restarts.{p}: {restarts:?}");
    }
}

#[test]
fn a_stage_of_each_chain_killed_or_hung_costs_no_brake() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (out, o) = run_ideal(
        "standby-each-chain",
        9,
        &["kill controller @3s", "stop estimator-b @5s for 400ms"],
        &[STANDBY],
    );
    assert!(o.status.success(), "{}", describe(&o));
    let r = json(&out.join("report.json"));
    only_restarted(&r, &["controller", "estimator-b"]);
    let faults = r["faults"].as_array().expect("faults");
    assert_eq!(faults.len(), 2, "{faults:?}");
    for f in faults {
        println!("{f}");
        let peak = f["peak_excursion_deg"].as_f64().expect("peak");
        assert!(peak <= EXCURSION_FAILOVER_DEG, "{f}");
        // Either chain's commands reached the drives throughout.
        assert!(f["outage_ms"].as_f64().is_some_and(|o| o < 5.0), "{f}");
    }
    assert_eq!(faults[1]["kind"], "hung", "{}", faults[1]);
    assert_eq!(faults[1]["detected_by"], "output lag", "{}", faults[1]);

    let hw = hardware_counters(&out);
    let red = &hw["redundancy"];
    println!("{red}");
    assert_eq!(red["standby"], true);
    assert_eq!(
        r["redundancy"], *red,
        "report.json says what the drives counted"
    );
    // The primary's controller died at 3 s: the standby took over within
    // two cycles of the last served one and served until the primary
    // was back; the primary leads again at the end.
    // (A cycle the host held the primary back past `failover_us` may have
    // failed over before: the kill's is the first event from 3 s on.)
    let events = red["events"].as_array().expect("events");
    let first = events
        .iter()
        .find(|e| e["cycle"].as_u64() >= Some(3000))
        .expect("a failover after the kill");
    assert_eq!(
        (first["kind"].as_str(), first["to"].as_str()),
        (Some("failover"), Some("standby")),
        "{first}"
    );
    let at = first["cycle"].as_u64().unwrap();
    assert!((3000..3100).contains(&at), "{first}");
    assert!(first["unserved_before"].as_u64().unwrap() <= 2, "{first}");
    assert!(red["served_by"][1].as_u64().unwrap() > 0, "{red}");
    assert_eq!(red["lead"], "primary", "{red}");
    // The standby's hang cost nothing the drives saw: after the primary
    // led again, the standby took over only a cycle whose primary command
    // the host held back past `failover_us` (on its own CPU it can), with
    // no cycle left without a command before it.
    let back = events
        .iter()
        .position(|e| e["to"] == "primary")
        .expect("the primary leads again");
    assert!(
        events[back..]
            .iter()
            .all(|e| e["to"] == "primary" || e["unserved_before"].as_u64() == Some(0)),
        "{events:?}"
    );
    // No brake from either fault.
    assert_eq!(hw["braked_cycles"], 0, "{hw}");
    // The standby runs below the primary: the drives find its command with
    // the next cycle's and compare it then. That is no late command of the
    // chain that serves.
    let cycles = hw["cycles"].as_u64().unwrap();
    let late = |k: &str| hw[k].as_u64().unwrap();
    assert!(late("late_commands_other_chain") > cycles / 2, "{hw}");
    assert!(late("late_commands") < cycles / 10, "{hw}");
    fault_trace::check(&out, 9.0);
}

#[test]
fn the_same_stage_killed_in_both_chains_brakes_and_both_restart() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (out, o) = run_ideal(
        "standby-both-chains",
        9,
        &["kill allocator @4s", "kill allocator-b @4s"],
        &[STANDBY],
    );
    assert!(o.status.success(), "{}", describe(&o));
    let r = json(&out.join("report.json"));
    only_restarted(&r, &["allocator", "allocator-b"]);
    assert_eq!(r["faults"].as_array().unwrap().len(), 2, "{}", r["faults"]);
    let hw = hardware_counters(&out);
    assert!(
        hw["braked_cycles"].as_u64().unwrap() > 0,
        "no command from either chain: {hw}"
    );
    assert_eq!(hw["redundancy"]["lead"], "primary", "{}", hw["redundancy"]);
    fault_trace::check(&out, 9.0);
}

/// A stall of the whole chain (`stall @4s for 30ms`: every stage of both
/// chains and sim-hardware stopped at once) is what no standby covers: the
/// drives brake as without it, and after the release the platform is back
/// as fast (`fault_trace::check_stall`). Nothing is taken for hung.
#[test]
fn a_stall_of_both_chains_brakes_briefly_and_costs_little() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (out, o) = run_ideal("standby-stall", 8, &["stall @4s for 30ms"], &[STANDBY]);
    assert!(o.status.success(), "{}", describe(&o));
    let r = json(&out.join("report.json"));
    assert_eq!(
        r["faults"].as_array().map(Vec::len),
        Some(0),
        "{}",
        r["faults"]
    );
    only_restarted(&r, &[]);
    assert_eq!(r["redundancy"]["standby"], true);
    fault_trace::check_stall(&out);
}

/// sim-hardware stands in for the drives, which no standby covers: killed
/// with the standby on (the default) it is restarted and resumes the plant
/// from its snapshot as without the standby, the plant frozen meanwhile
/// (0.01°, far within the failover bound), nobody else restarted, and both
/// chains run on into the resumed drives: the primary leads.
#[test]
fn a_killed_sim_hardware_resumes_with_both_chains() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (out, o) = run_ideal(
        "standby-sim-hardware",
        7,
        &["kill sim-hardware @3s"],
        &[STANDBY],
    );
    assert!(o.status.success(), "{}", describe(&o));
    let r = json(&out.join("report.json"));
    only_restarted(&r, &["sim-hardware"]);
    let faults = r["faults"].as_array().expect("faults");
    assert_eq!(faults.len(), 1, "{faults:?}");
    let f = &faults[0];
    println!("{f}");
    assert_eq!(
        (f["kind"].as_str(), f["detected_by"].as_str()),
        (Some("killed"), Some("exit"))
    );
    let peak = f["peak_excursion_deg"].as_f64().expect("peak");
    assert!(peak <= EXCURSION_FAILOVER_DEG, "{f}");
    // The resumed drives: the scenario ran to its end from the snapshot,
    // the primary chain serving.
    let hw = hardware_counters(&out);
    assert!(
        hw["resumed_after_cycle"]
            .as_u64()
            .is_some_and(|c| (3000..3100).contains(&c)),
        "{hw}"
    );
    assert_eq!(hw["cycles"], 7000, "{hw}");
    assert_eq!(hw["stopped_by"], "end of scenario", "{hw}");
    let red = &hw["redundancy"];
    assert_eq!(red["standby"], true, "{red}");
    assert_eq!(red["lead"], "primary", "{red}");
    assert!(red["served_by"][0].as_u64().unwrap() > 3000, "{red}");
    fault_trace::check(&out, 7.0);
}
