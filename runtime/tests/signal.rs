//! SIGTERM ends run_loop and latches shutdown_requested(). In a test binary
//! of its own: the latch is process-wide.

mod common;

use std::time::Duration;

use common::{unique_prefix, with_timeout};
use runtime::cycle::{run_loop, Control, LoopExit, LoopSettings, WakeReason};
use runtime::ipc::IpcNode;
use runtime::shutdown::shutdown_requested;
use shared_types::services::HW_RAW;
use shared_types::RawHw;

#[test]
fn sigterm_ends_the_loop() {
    let prefix = unique_prefix();
    let _left = common::Leftovers(prefix.clone());
    let p = prefix.clone();
    let (exit, ticks, sigcont_survived) = with_timeout(Duration::from_secs(20), move || {
        let node = IpcNode::new("test_sig", Some(&p)).expect("node");
        let input = node.input::<RawHw>(HW_RAW).expect("input");
        assert!(!shutdown_requested());
        let pid = std::process::id().to_string();
        let kill = move |sig: &str| {
            std::process::Command::new("kill")
                .args([sig, &pid])
                .status()
                .expect("kill");
        };
        let k = kill.clone();
        std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(200));
            k("-CONT"); // an EINTR that must not end the loop
            std::thread::sleep(Duration::from_millis(200));
            k("-TERM");
        });
        let mut ticks = 0u32;
        let t0 = std::time::Instant::now();
        let mut after_cont = false;
        let settings = LoopSettings {
            deadline: Duration::from_millis(30),
            housekeeping: Some(Duration::from_millis(10)),
            poll_phase: None,
            warm_lead: None,
        };
        let exit = run_loop(&input, settings, |why| {
            if why == WakeReason::Tick {
                ticks += 1;
            }
            if t0.elapsed() > Duration::from_millis(300) {
                after_cont = true;
            }
            if t0.elapsed() > Duration::from_secs(10) {
                Control::Stop
            } else {
                Control::Continue
            }
        })
        .expect("run_loop");
        (exit, ticks, after_cont)
    });
    assert_eq!(exit, LoopExit::Shutdown);
    assert!(sigcont_survived, "the loop ended before SIGTERM");
    assert!(ticks > 10);
    assert!(shutdown_requested());
    assert!(shutdown_requested(), "the request must stay latched");
    common::clean_up(&prefix);
}
