//! Publisher thread and subscriber through the runtime wrappers, in one
//! process, each test with its own iceoryx2 prefix.

mod common;

use std::time::Duration;

use common::{cpu_ticks, thread_cpu_ns, unique_prefix, with_timeout};
use runtime::clock::monotonic_ns;
use runtime::cycle::{run_loop, Control, LoopExit, LoopSettings, WakeReason};
use runtime::ipc::IpcNode;
use runtime::timing::StageTimers;
use shared_types::services::{B_HW_WINCH_CMD, HW_RAW, HW_WINCH_CMD};
use shared_types::{HasHeader, RawHw, WinchCmd, FLAG_STANDBY_SERVES};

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
    let _left = common::Leftovers(prefix.clone());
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
                &input,
                LoopSettings::new(Duration::from_millis(20)),
                |why| {
                    match why {
                        WakeReason::Input => {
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
                        WakeReason::Deadline => deadlines += 1,
                        WakeReason::Tick => ticks += 1,
                        WakeReason::Warm => panic!("no warm-up was asked for"),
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
    common::clean_up(&prefix);
}

#[test]
fn slow_consumer_counts_losses() {
    let prefix = unique_prefix();
    let _left = common::Leftovers(prefix.clone());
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
    common::clean_up(&prefix);
}

#[test]
fn a_phase_polled_input_takes_every_sample_without_a_listener_and_without_spinning() {
    // The standby's sensor: no listener on `hw/raw`, a poll at a phase
    // after each tick of the newest sample. A publisher at 1 kHz whose
    // samples carry their tick as `origin_ns`, as the hardware's do.
    const N: u64 = 200;
    let prefix = unique_prefix();
    let _left = common::Leftovers(prefix.clone());
    let p = prefix.clone();
    let (received, overwritten, polls, listeners) =
        with_timeout(Duration::from_secs(20), move || {
            let node = IpcNode::new("test_polled", Some(&p)).expect("node");
            let input = node.input_polled::<RawHw>(HW_RAW, 4).expect("raw");
            let q = p.clone();
            let publisher = std::thread::spawn(move || publish_at_1khz(&q, N, 20));
            let mut polls = 0u64;
            let settings = LoopSettings {
                poll_phase: Some(Duration::from_micros(200)),
                ..LoopSettings::new(Duration::from_millis(5))
            };
            let t0 = std::time::Instant::now();
            run_loop(&input, settings, |why| {
                if why == WakeReason::Input {
                    polls += 1;
                    let _ = input.drain_latest().expect("drain");
                }
                if publisher.is_finished() || t0.elapsed() > Duration::from_secs(10) {
                    Control::Stop
                } else {
                    Control::Continue
                }
            })
            .expect("run_loop");
            let listeners = publisher.join().expect("publisher");
            let c = input.counters();
            (c.received, c.overwritten, polls, listeners)
        });
    println!("phase-polled: {received} received, {overwritten} overwritten, {polls} polls");
    assert_eq!(listeners, 0, "a polled input has no listener");
    assert_eq!(
        received + overwritten,
        N,
        "every sample taken or counted lost"
    );
    assert!(received >= N - 10, "{received} of {N}");
    // One poll a sample, a retry when the next is late, one a period
    // before the first: a spinning loop would poll thousands of times.
    assert!(polls <= 4 * N, "{polls} polls for {N} samples");
    common::clean_up(&prefix);
}

#[test]
fn the_warm_up_wakes_once_per_sample_its_lead_before_the_next_is_due() {
    // A stage with a warm-up lead: after each sample the loop wakes with
    // `Warm` once, no sooner than `lead` before the next sample is due (the
    // newest `origin_ns` plus a period), and not again until a sample
    // came; after the last sample at most one more.
    const N: u64 = 200;
    const LEAD_NS: u64 = 300_000;
    let prefix = unique_prefix();
    let _left = common::Leftovers(prefix.clone());
    let p = prefix.clone();
    let (events, early, lost) = with_timeout(Duration::from_secs(20), move || {
        let node = IpcNode::new("test_warm", Some(&p)).expect("node");
        let input = node.input::<RawHw>(HW_RAW).expect("raw");
        let q = p.clone();
        // silent for longer than a period or two before the end
        let publisher = std::thread::spawn(move || publish_at_1khz(&q, N, 30));
        let settings = LoopSettings {
            warm_lead: Some(Duration::from_nanos(LEAD_NS)),
            ..LoopSettings::new(Duration::from_millis(5))
        };
        let (mut events, mut early) = (Vec::new(), 0u32);
        let mut newest_origin = 0u64;
        let t0 = std::time::Instant::now();
        run_loop(&input, settings, |why| {
            match why {
                WakeReason::Input => {
                    if let Some(s) = input.drain_latest().expect("drain") {
                        newest_origin = s.header.origin_ns;
                        events.push('i');
                    }
                }
                WakeReason::Warm => {
                    events.push('w');
                    if monotonic_ns() + LEAD_NS < newest_origin + 1_000_000 {
                        early += 1;
                    }
                }
                _ => {}
            }
            if publisher.is_finished() || t0.elapsed() > Duration::from_secs(10) {
                Control::Stop
            } else {
                Control::Continue
            }
        })
        .expect("run_loop");
        publisher.join().expect("publisher");
        let lost = input.counters().lost();
        (events.into_iter().collect::<String>(), early, lost)
    });
    let warms = events.matches('w').count() as u64;
    let inputs = events.matches('i').count() as u64;
    println!("warm-up: {inputs} inputs, {lost} superseded, {warms} warm-ups");
    assert_eq!(early, 0, "a warm-up came before its lead: {events}");
    assert!(
        !events.contains("ww"),
        "two warm-ups without a sample: {events}"
    );
    assert!(
        !events.starts_with('w'),
        "a warm-up before any sample: {events}"
    );
    // every sample woken for, or superseded in a drain after the host
    // held the loop back (counted): none vanished
    assert!(
        inputs + lost >= N - 10,
        "{inputs} woken for and {lost} superseded of {N}"
    );
    assert!(inputs >= N / 2, "{inputs} of {N}: too few to judge");
    // one per sample but the last's (and those whose next sample came
    // before the warm-up's time): not one a loop pass
    assert!(
        warms >= inputs / 2 && warms <= inputs,
        "{warms} warm-ups for {inputs} samples"
    );
    common::clean_up(&prefix);
}

#[test]
fn silent_input_wakes_at_every_deadline_without_spinning() {
    // No publisher at all: the loop lives on its alarm alone (the
    // listener's `sem_wait` is bounded by a per-thread POSIX timer).
    let prefix = unique_prefix();
    let _left = common::Leftovers(prefix.clone());
    let p = prefix.clone();
    let (wakes, deadlines, ticks, elapsed) = with_timeout(Duration::from_secs(20), move || {
        let node = IpcNode::new("test_silent", Some(&p)).expect("node");
        let input = node.input::<RawHw>(HW_RAW).expect("raw");
        let (mut wakes, mut deadlines, mut ticks) = (0u64, 0u32, 0u32);
        let t0 = std::time::Instant::now();
        let settings = LoopSettings {
            deadline: Duration::from_millis(5),
            housekeeping: Some(Duration::from_millis(20)),
            poll_phase: None,
            warm_lead: None,
        };
        run_loop(&input, settings, |why| {
            wakes += 1;
            match why {
                WakeReason::Deadline => deadlines += 1,
                WakeReason::Tick => ticks += 1,
                WakeReason::Input => panic!("woken for an input nobody publishes"),
                WakeReason::Warm => panic!("no warm-up was asked for"),
            }
            if t0.elapsed() >= Duration::from_millis(300) {
                Control::Stop
            } else {
                Control::Continue
            }
        })
        .expect("run_loop");
        (wakes, deadlines, ticks, t0.elapsed())
    });
    println!(
        "silent input: {deadlines} deadlines, {ticks} ticks, {wakes} callbacks in {elapsed:?}"
    );
    // 300 ms at a 5 ms deadline is 60 deadlines: a loop that missed its
    // alarm would see none, a spinning one thousands.
    assert!((40..=61).contains(&deadlines), "{deadlines} deadlines");
    assert!((10..=16).contains(&ticks), "{ticks} ticks");
    assert!(wakes <= 80, "{wakes} callbacks");
    common::clean_up(&prefix);
}

#[test]
fn standby_commands_wake_the_primary_command_listener_while_the_standby_serves() {
    // The drives wait on one listener for both chains: a standby command
    // that carries FLAG_STANDBY_SERVES must wake a waiter on
    // `hw/winch-cmd` long before its deadline, one without it must not
    // (it waits in its port), and the samples stay on their own service.
    let prefix = unique_prefix();
    let _left = common::Leftovers(prefix.clone());
    let p = prefix.clone();
    let (quiet, got_quiet, waited, got, waited_for) =
        with_timeout(Duration::from_secs(20), move || {
            let node = IpcNode::new("test_drives", Some(&p)).expect("node");
            let cmd = node.input::<WinchCmd>(HW_WINCH_CMD).expect("cmd");
            let cmd_b = node
                .input_polled::<WinchCmd>(B_HW_WINCH_CMD, 4)
                .expect("cmd b");
            let q = p.clone();
            let t0 = std::time::Instant::now();
            let sender = std::thread::spawn(move || {
                let node = IpcNode::new("test_alloc_b", Some(&q)).expect("node b");
                let mut out = node.output::<WinchCmd>(B_HW_WINCH_CMD).expect("out b");
                std::thread::sleep(Duration::from_millis(50));
                out.publish_stamped(WinchCmd::default(), monotonic_ns())
                    .expect("publish");
                std::thread::sleep(Duration::from_millis(350));
                let mut serving = WinchCmd::default();
                serving.header.flags = FLAG_STANDBY_SERVES;
                out.publish_stamped(serving, monotonic_ns())
                    .expect("publish");
                std::thread::sleep(Duration::from_millis(100));
                out.unnotified()
            });
            let wait = |deadline: u64| {
                let mut w = runtime::ipc::Waited::Interrupted;
                while w == runtime::ipc::Waited::Interrupted {
                    w = cmd.wait_until(deadline);
                }
                w
            };
            // Until 300 ms: the command without the flag comes, silently.
            let quiet = wait(monotonic_ns() + 300_000_000);
            let got_quiet = cmd_b.drain_latest().expect("drain").is_some();
            let deadline = monotonic_ns() + 5_000_000_000;
            let waited = wait(deadline);
            let waited_for = t0.elapsed();
            let got = cmd_b
                .drain_latest()
                .expect("drain")
                .is_some_and(|c| c.header.flags & FLAG_STANDBY_SERVES != 0);
            let own = cmd.drain_latest().expect("drain own").is_some();
            assert!(!own, "the standby's sample landed on hw/winch-cmd");
            let unnotified = sender.join().expect("sender");
            assert_eq!(unnotified, 1, "samples published without a notification");
            (quiet, got_quiet, waited, got, waited_for)
        });
    assert_eq!(
        quiet,
        runtime::ipc::Waited::Deadline,
        "a standby command without FLAG_STANDBY_SERVES woke the drives"
    );
    assert!(
        got_quiet,
        "the quiet standby command is not on b/hw/winch-cmd"
    );
    assert_eq!(
        waited,
        runtime::ipc::Waited::Notified,
        "after {waited_for:?}"
    );
    assert!(got, "the standby's command is not on b/hw/winch-cmd");
    assert!(
        waited_for < Duration::from_secs(4),
        "woken only by the deadline"
    );
    common::clean_up(&prefix);
}

#[test]
fn a_served_wait_leaves_the_alarm_where_the_next_wait_ends() {
    // The clock served early leaves its alarm at the next cycle's
    // deadline: the wait after its next publish then sets no timer (a
    // system call on the sensor's path). Told nothing, it disarms.
    use runtime::ipc::{alarm, serve_on_until, Served, Waited};
    let prefix = unique_prefix();
    let _left = common::Leftovers(prefix.clone());
    let p = prefix.clone();
    let (left_at, next, sets_in_wait, disarmed) =
        with_timeout(Duration::from_secs(20), move || {
            let node = IpcNode::new("test_clock", Some(&p)).expect("node");
            let cmd = node.input::<WinchCmd>(HW_WINCH_CMD).expect("cmd");
            let now = monotonic_ns();
            let next = now + 30_000_000;
            let served = serve_on_until(cmd.listener(), now + 10_000_000, Some(next), || true);
            assert_eq!(served, Served::Done);
            let (left_at, sets) = alarm::state();
            // the next wait, to that deadline: nothing notifies it
            let mut w = Waited::Interrupted;
            while w == Waited::Interrupted {
                w = cmd.wait_until(next);
            }
            assert_eq!(w, Waited::Deadline);
            assert!(monotonic_ns() >= next);
            // one set only: the disarm once the alarm fired
            let sets_in_wait = alarm::state().1 - sets;
            let now = monotonic_ns();
            let served = serve_on_until(cmd.listener(), now + 10_000_000, None, || true);
            assert_eq!(served, Served::Done);
            (left_at, next, sets_in_wait, alarm::state().0)
        });
    assert_eq!(
        left_at, next,
        "served early, the alarm is not at the next deadline"
    );
    assert_eq!(
        sets_in_wait, 1,
        "the wait to the deadline the alarm was left at set it again"
    );
    assert_eq!(disarmed, 0, "told no next deadline, the alarm stays armed");
    common::clean_up(&prefix);
}

/// `n` samples on `hw/raw` of `prefix` at 1 kHz, each carrying its tick
/// as `origin_ns` (as the hardware's do), then `quiet_ms` of silence; the
/// listeners the output had when it opened.
fn publish_at_1khz(prefix: &str, n: u64, quiet_ms: u64) -> usize {
    let node = IpcNode::new("test_hw", Some(prefix)).expect("node hw");
    let mut out = node.output::<RawHw>(HW_RAW).expect("out");
    let listeners = out.number_of_listeners();
    let start = monotonic_ns() + 20_000_000;
    for k in 0..n {
        let t_k = start + k * 1_000_000;
        runtime::clock::sleep_until_ns(t_k);
        let mut raw = RawHw::default();
        raw.header.cycle = k;
        raw.header.seq = k;
        raw.header.origin_ns = t_k;
        out.publish_stamped(raw, monotonic_ns()).expect("publish");
    }
    std::thread::sleep(Duration::from_millis(quiet_ms));
    listeners
}

#[test]
fn a_sample_loaned_ahead_is_unseen_until_published_and_each_publish_takes_one() {
    // `Output::preloan` loans the next publish's sample early: nothing
    // reaches a subscriber until the publish, a second preloan keeps the
    // one loaned, the publish sends the value it is given (stamped as any),
    // and a thousand rounds of loan-ahead and publish exhaust nothing.
    let prefix = unique_prefix();
    let _left = common::Leftovers(prefix.clone());
    let p = prefix.clone();
    with_timeout(Duration::from_secs(20), move || {
        let node = IpcNode::new("test_preloan", Some(&p)).expect("node");
        let input = node.input::<RawHw>(HW_RAW).expect("input");
        let mut out = node.output::<RawHw>(HW_RAW).expect("output");
        out.connect();
        input.connect();
        assert!(!out.has_preloaned());
        out.preloan();
        out.preloan();
        assert!(out.has_preloaned());
        assert_eq!(
            input.drain_latest().expect("drain"),
            None,
            "seen before it was sent"
        );
        assert_eq!(out.sent(), 0);
        for cycle in 0..1000u64 {
            let mut s = RawHw::default();
            s.header.cycle = cycle;
            s.header.origin_ns = monotonic_ns();
            out.publish_stamped(s, monotonic_ns()).expect("publish");
            assert!(
                !out.has_preloaned(),
                "cycle {cycle}: the loan was not taken"
            );
            let got = input.drain_latest().expect("drain").expect("the sample");
            assert_eq!(got.header.cycle, cycle);
            assert_eq!(got.header.seq, cycle);
            assert_eq!(got.header.epoch, out.epoch());
            // the next one ahead, but every tenth publish loans its own
            if cycle % 10 != 9 {
                out.preloan();
            }
        }
        assert_eq!(out.sent(), 1000);
        // cycles 10, 20, …, 990 loaned at their publish
        assert_eq!(out.sent_preloaned(), 1000 - 99);
        // an output dropped with a sample still loaned gives it back
        out.preloan();
        drop(out);
        assert_eq!(input.drain_latest().expect("drain"), None);
    });
    common::clean_up(&prefix);
}
