//! The `stillwater sim` command line: outputs, refused launch files and
//! overrides (exit code 2, the key named, nothing run); the PGO build
//! script's arguments.

use std::process::Command;
use std::time::Duration;

use stillwater_tests::{bin, fresh_dir, run_with_timeout};

fn stillwater() -> Command {
    Command::new(bin("stillwater"))
}

#[test]
fn sim_writes_trace_metrics_and_plots() {
    let out = fresh_dir("sim-out");
    let o = run_with_timeout(
        stillwater()
            .args(["sim", "--duration", "4", "--quiet", "--out"])
            .arg(&out),
        Duration::from_secs(120),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let csv = std::fs::read_to_string(out.join("trace.csv")).unwrap();
    let header = csv.lines().next().unwrap();
    for col in [
        "t_s",
        "alpha_d_deg",
        "beta_d_deg",
        "gamma_d_deg",
        "alpha_deg",
        "beta_deg",
        "gamma_deg",
        "alpha_est_deg",
        "beta_est_deg",
        "gamma_est_deg",
        "wx_dps",
        "wy_dps",
        "wz_dps",
        "mx_nm",
        "my_nm",
        "mz_nm",
        "t1_n",
        "t2_n",
        "t3_n",
        "t4_n",
        "mex_nm",
        "mey_nm",
        "mez_nm",
    ] {
        assert!(
            header.split(',').any(|c| c == col),
            "column {col} missing in {header}"
        );
    }
    assert_eq!(csv.lines().count(), 4001);
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    assert_eq!(m["scenario"], "sine");
    assert_eq!(m["controller"], "digftsmc");
    assert_eq!(
        m["error_deg"]["max_abs_after_3s"].as_array().unwrap().len(),
        3
    );
    assert_eq!(m["error_deg"]["rms_after_3s"].as_array().unwrap().len(), 3);
    assert!(m["tension_n"]["min"].as_f64().unwrap() >= 10.0);
    assert!(m["tension_n"]["max"].as_f64().unwrap() <= 200.0);
    assert_eq!(m["tension_n"]["saturated_cycles"], 0);
    assert_eq!(m["estimate_error_deg"]["rms"].as_array().unwrap().len(), 3);
    assert!(m["wall_s"].as_f64().unwrap() > 0.0);
    for svg in [
        "attitude.svg",
        "errors.svg",
        "tensions.svg",
        "torques.svg",
        "rates.svg",
        "disturbance.svg",
    ] {
        let s = std::fs::read_to_string(out.join(svg)).unwrap();
        assert!(s.starts_with("<svg") && s.contains("</svg>"), "{svg}");
    }
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn step_metrics_and_compare() {
    let out = fresh_dir("sim-compare");
    let o = run_with_timeout(
        stillwater()
            .args([
                "sim",
                "--compare",
                "--scenario",
                "step",
                "--duration",
                "4",
                "--quiet",
                "--out",
            ])
            .arg(&out),
        Duration::from_secs(180),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let table = String::from_utf8_lossy(&o.stdout);
    for c in ["digftsmc", "gftsmc", "smc"] {
        assert!(table.contains(c), "{table}");
        let m: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(out.join(c).join("metrics.json")).unwrap(),
        )
        .unwrap();
        assert_eq!(m["step"]["overshoot_pct"].as_array().unwrap().len(), 3);
        assert_eq!(m["step"]["settling_2pct_s"].as_array().unwrap().len(), 3);
    }
    assert!(out.join("compare_attitude.svg").exists());
    let _ = std::fs::remove_dir_all(&out);
}

fn refused(args: &[&str], key: &str) {
    let out = fresh_dir("refused");
    let o = run_with_timeout(
        stillwater().args(args).arg("--out").arg(&out),
        Duration::from_secs(60),
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
    assert!(
        err.contains(key),
        "{args:?}: the message must name {key}: {err}"
    );
    assert!(!out.join("trace.csv").exists(), "nothing may run");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn bad_overrides_are_refused_with_the_key_named() {
    refused(&["sim", "--set", "waves.gian=0"], "waves.gian");
    refused(&["sim", "--set", "waves.gain=lots"], "waves.gain");
    refused(
        &["sim", "--set", "controller.digftsmc.a1=0.9"],
        "controller.digftsmc.a1",
    );
    refused(
        &["sim", "--set", "controller.digftsmc.a2=1.5"],
        "controller.digftsmc.a2",
    );
    refused(
        &["sim", "--set", "controller.gftsmc.k5=-3"],
        "controller.gftsmc.k5",
    );
    refused(
        &["sim", "--set", "supervisor.lag_cycles=1"],
        "supervisor.lag_cycles",
    );
    refused(
        &["sim", "--set", "supervisor.lag_ms=100"],
        "supervisor.lag_ms",
    );
    refused(&["sim", "--set", "noequals"], "noequals");
    refused(&["sim", "--duration", "-1"], "run.duration_s");
    // bench: rounds of a comparison that is not asked for, or out of range
    refused(&["bench", "--cycles", "2000", "--rounds", "3"], "--rounds");
    refused(&["bench", "--compare-standby", "--rounds", "0"], "--rounds");
    refused(&["bench", "--repeat", "0"], "--repeat");
}

#[test]
fn bad_launch_files_are_refused() {
    let dir = fresh_dir("launch-files");
    let cases = [
        ("broken.toml", "[waves\ngain = 1", "broken.toml"),
        ("unknown.toml", "[waves]\ngian = 1.0\n", "waves.gian"),
        ("section.toml", "[wavez]\ngain = 1.0\n", "wavez"),
        ("type.toml", "[run]\nseed = \"x\"\n", "run.seed"),
        (
            "range.toml",
            "[platform]\ntension_max_n = 5.0\n",
            "platform.tension_max_n",
        ),
    ];
    for (name, text, key) in cases {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        refused(&["sim", p.to_str().unwrap()], key);
    }
    // and a good partial file works: only what it changes
    let p = dir.join("good.toml");
    std::fs::write(&p, "[run]\nduration_s = 1.0\n[waves]\ngain = 0.0\n").unwrap();
    let out = dir.join("out");
    let o = run_with_timeout(
        stillwater()
            .arg("sim")
            .arg(&p)
            .args(["--quiet", "--out"])
            .arg(&out),
        Duration::from_secs(60),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(
        std::fs::read_to_string(out.join("trace.csv"))
            .unwrap()
            .lines()
            .count(),
        1001
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// `scripts/pgo-build` (the profile-guided build, docs/BENCHMARKS.md)
/// explains itself and refuses what it does not take before it builds
/// anything.
#[test]
fn the_pgo_build_script_explains_itself_and_refuses_bad_arguments() {
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/pgo-build");
    let run = |args: &[&str]| {
        run_with_timeout(
            Command::new("bash").arg(&script).args(args),
            Duration::from_secs(30),
        )
    };
    let help = run(&["--help"]);
    assert_eq!(help.status.code(), Some(0));
    let text = String::from_utf8_lossy(&help.stdout);
    assert!(text.contains("Usage: scripts/pgo-build"), "{text}");
    assert!(text.contains("target/pgo/release"), "{text}");
    for (args, says) in [
        (&["--cycles", "many"][..], "whole number"),
        (&["--cycles"][..], "needs a number"),
        (&["--fast"][..], "unknown argument '--fast'"),
    ] {
        let o = run(args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: {err}");
    }
}
