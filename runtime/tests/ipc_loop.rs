//! Publisher thread and subscriber through the runtime wrappers, in one
//! process, each test with its own iceoryx2 prefix.

mod common;

use std::time::Duration;

use common::{cpu_ticks, leftovers, thread_cpu_ns, unique_prefix, with_timeout};
use runtime::clock::monotonic_ns;
use runtime::cycle::{run_loop, Control, LoopExit, LoopSettings, WakeReason};
use runtime::ipc::IpcNode;
use runtime::timing::StageTimers;
use shared_types::services::{HW_RAW, SENSE_SAMPLE};
use shared_types::{HasHeader, RawHw, SenseSample};

/// Publishes `n` RawHw samples at `period` on `prefix`, after `start_delay`.
fn spawn_publisher(
    prefix: String,
    n: u64,
    period: Duration,
    start_delay: Duration,
) -> std::thread::JoinHandle<u64> {
    std::thread::spawn(move || {
        let node = IpcNode::new("test_pub", Some(&prefix)).expect("pub node");
        let mut out = node.output::<RawHw>(HW_RAW).expect("output");
        std::thread::sleep(start_delay);
        let mut next = std::time::Instant::now();
        for i in 0..n {
            let mut s = RawHw::default();
            s.header.cycle = i;
            s.header.origin_ns = monotonic_ns();
            out.publish_stamped(s, monotonic_ns()).expect("publish");
            next += period;
            if let Some(d) = next.checked_duration_since(std::time::Instant::now()) {
                std::thread::sleep(d);
            }
        }
        // Let the subscriber take the last ones before the publisher (and its
        // data segment) go away.
        std::thread::sleep(Duration::from_millis(50));
        out.sent()
    })
}

#[test]
fn five_hundred_samples_at_1khz_through_run_loop() {
    let prefix = unique_prefix();
    let p = prefix.clone();
    let (received, cycles_seen, counters, ticks, deadlines, cpu, timers_summary) =
        with_timeout(Duration::from_secs(20), move || {
            let node = IpcNode::new("test_sub", Some(&p)).expect("sub node");
            let input = node.input::<RawHw>(HW_RAW).expect("input");
            let publisher = spawn_publisher(
                p.clone(),
                500,
                Duration::from_millis(1),
                Duration::from_millis(100),
            );

            let mut timers = StageTimers::new().expect("timers");
            let mut received = 0u64;
            let mut last_cycle = None;
            let mut ticks = 0u32;
            let mut deadlines = 0u32;
            let cpu0 = cpu_ticks();
            let thread0 = thread_cpu_ns();
            let t0 = std::time::Instant::now();
            let exit = run_loop(
                &[&input],
                LoopSettings::new(Duration::from_millis(20)),
                |why| {
                    match why {
                        WakeReason::Input(0) => {
                            let now = monotonic_ns();
                            match input.drain_latest() {
                                Ok(Some(s)) => {
                                    received += 1;
                                    timers.record_arrival(now);
                                    timers.record(
                                        StageTimers::INPUT_AGE,
                                        now.saturating_sub(s.header().origin_ns),
                                    );
                                    last_cycle = Some(s.header.cycle);
                                }
                                Ok(None) => {}
                                Err(e) => panic!("drain: {e}"),
                            }
                        }
                        WakeReason::Deadline(_) => deadlines += 1,
                        WakeReason::Tick => ticks += 1,
                        WakeReason::Input(_) => unreachable!(),
                    }
                    if last_cycle == Some(499) || t0.elapsed() > Duration::from_secs(10) {
                        Control::Stop
                    } else {
                        Control::Continue
                    }
                },
            )
            .expect("run_loop");
            assert_eq!(exit, LoopExit::Stopped);
            let elapsed = t0.elapsed();
            let loop_cpu_ms = (thread_cpu_ns() - thread0) as f64 / 1e6;
            let cpu1 = cpu_ticks();
            let sent = publisher.join().expect("publisher thread");
            assert_eq!(sent, 500);
            let tck = 100.0; // USER_HZ
            let cpu = (
                elapsed,
                loop_cpu_ms,
                (cpu1.0 - cpu0.0) as f64 / tck,
                (cpu1.1 - cpu0.1) as f64 / tck,
            );
            (
                received,
                last_cycle,
                input.counters(),
                ticks,
                deadlines,
                cpu,
                timers.summary(StageTimers::INPUT_AGE),
            )
        });
    let (elapsed, loop_cpu_ms, user_s, sys_s) = cpu;
    println!(
        "run_loop thread alone: {loop_cpu_ms:.1} ms CPU in {elapsed:?} = {:.1} % of one core",
        loop_cpu_ms / 10.0 / elapsed.as_secs_f64()
    );
    println!(
        "run_loop: {received} wakes with data in {elapsed:?}; process CPU user {user_s:.2} s sys {sys_s:.2} s \
         (both threads: publisher + subscriber) = {:.0} % of one core",
        100.0 * (user_s + sys_s) / elapsed.as_secs_f64()
    );
    println!("one-hop input age (µs): {timers_summary:?}");
    println!("counters: {counters:?}, ticks {ticks}, deadline wakes {deadlines}");
    assert_eq!(cycles_seen, Some(499));
    // Every sample was either acted on or counted as lost.
    assert_eq!(received + counters.lost(), 500, "{counters:?}");
    assert_eq!(counters.received, 500 - counters.overwritten);
    assert_eq!(counters.out_of_order, 0);
    assert!(ticks >= 1, "housekeeping tick never fired");
    // The publisher starts 100 ms after the loop with a 20 ms deadline.
    assert!(deadlines >= 1, "a silent input was never flagged");
    runtime::ipc::remove_run_leftovers(&prefix).expect("cleanup");
    assert!(
        leftovers(&prefix).is_empty(),
        "left behind: {:?}",
        leftovers(&prefix)
    );
}

#[test]
fn slow_consumer_counts_losses() {
    let prefix = unique_prefix();
    let p = prefix.clone();
    let (got, counters) = with_timeout(Duration::from_secs(20), move || {
        let node = IpcNode::new("test_slow", Some(&p)).expect("node");
        let input = node.input::<RawHw>(HW_RAW).expect("input");
        let publisher = spawn_publisher(
            p.clone(),
            200,
            Duration::from_millis(1),
            Duration::from_millis(100),
        );
        let mut got = 0u64;
        let mut last = None;
        let t0 = std::time::Instant::now();
        // Drain only every 10 ms: with a buffer of 4 most samples are
        // overwritten, the others skipped.
        // Poll fast until the first sample (so that sample 0 is seen: losses
        // count from the first sample seen), then drain every 10 ms.
        while last.is_none() && t0.elapsed() < Duration::from_secs(10) {
            std::thread::sleep(Duration::from_micros(200));
            if let Some(s) = input.drain_latest().expect("drain") {
                got += 1;
                last = Some(s.header.cycle);
            }
        }
        while last != Some(199) && t0.elapsed() < Duration::from_secs(10) {
            std::thread::sleep(Duration::from_millis(10));
            if let Some(s) = input.drain_latest().expect("drain") {
                got += 1;
                last = Some(s.header.cycle);
            }
        }
        publisher.join().expect("publisher thread");
        (got, input.counters())
    });
    println!("slow consumer: acted on {got}, {counters:?}");
    assert_eq!(got + counters.lost(), 200, "{counters:?}");
    assert!(counters.overwritten > 0, "{counters:?}");
    assert!(counters.skipped > 0, "{counters:?}");
    runtime::ipc::remove_run_leftovers(&prefix).expect("cleanup");
    assert!(
        leftovers(&prefix).is_empty(),
        "left behind: {:?}",
        leftovers(&prefix)
    );
}

#[test]
fn two_inputs_do_not_spin() {
    // Two listeners in one WaitSet (iceoryx2 #1680): only one is fed; the
    // loop must sleep between its samples.
    let prefix = unique_prefix();
    let p = prefix.clone();
    let (wakes, cpu_s, elapsed) = with_timeout(Duration::from_secs(20), move || {
        let node = IpcNode::new("test_two", Some(&p)).expect("node");
        let raw = node.input::<RawHw>(HW_RAW).expect("raw");
        let sense = node.input::<SenseSample>(SENSE_SAMPLE).expect("sense");
        let mut sense_out = node.output::<SenseSample>(SENSE_SAMPLE).expect("sense out");
        sense_out
            .publish_stamped(SenseSample::default(), monotonic_ns())
            .expect("pub");
        let publisher = spawn_publisher(p.clone(), 1000, Duration::from_millis(1), Duration::ZERO);
        let mut wakes = 0u64;
        let mut done = false;
        let cpu0 = cpu_ticks();
        let t0 = std::time::Instant::now();
        run_loop(
            &[&raw, &sense],
            LoopSettings::new(Duration::from_millis(50)),
            |why| {
                wakes += 1;
                match why {
                    WakeReason::Input(0) => {
                        if let Ok(Some(s)) = raw.drain_latest() {
                            done = s.header.cycle == 999;
                        }
                    }
                    WakeReason::Input(1) => {
                        let _ = sense.drain_latest();
                    }
                    _ => {}
                }
                if done || t0.elapsed() > Duration::from_secs(10) {
                    Control::Stop
                } else {
                    Control::Continue
                }
            },
        )
        .expect("run_loop");
        let elapsed = t0.elapsed();
        let cpu1 = cpu_ticks();
        publisher.join().expect("publisher");
        (
            wakes,
            ((cpu1.0 + cpu1.1) - (cpu0.0 + cpu0.1)) as f64 / 100.0,
            elapsed,
        )
    });
    println!(
        "two inputs: {wakes} callbacks in {elapsed:?}, process CPU {cpu_s:.2} s ({:.0} % of one core, incl. the publisher)",
        100.0 * cpu_s / elapsed.as_secs_f64()
    );
    // A spinning WaitSet would call back millions of times.
    assert!(wakes < 20_000, "{wakes} callbacks: the WaitSet is spinning");
    runtime::ipc::remove_run_leftovers(&prefix).expect("cleanup");
    assert!(
        leftovers(&prefix).is_empty(),
        "left behind: {:?}",
        leftovers(&prefix)
    );
}
