//! [`Input`]: the receiving side of a service, subscriber plus listener;
//! its drains with their counting, and its waits to an absolute deadline
//! ([`Input::wait_until`], [`serve_on_until`]); [`Wakeable`], what
//! [`crate::cycle::run_loop`] waits on.

use std::cell::Cell;
use std::fmt::Debug;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::{PortFactory, ZeroCopySend};
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use shared_types::HasHeader;

use super::{alarm, InputCounters, IpcError, Transport};

/// How [`Input::wait_until`] returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Waited {
    /// A notification is pending.
    Notified,
    /// The deadline passed first.
    Deadline,
    /// A signal interrupted the wait: check for shutdown, then wait again.
    Interrupted,
    /// The wait failed (do not retry in a loop): the errno of the alarm's
    /// `timer_settime`, or -1 when the listener's `sem_wait` failed.
    Failed(i32),
}

/// How [`serve_on_until`] ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Served {
    /// The drain reported that it got what it waited for.
    Done,
    /// The deadline came first.
    Deadline,
    /// Shutdown was requested.
    Shutdown,
    /// The wait failed ([`Waited::Failed`]'s code); the call slept to the
    /// deadline instead of spinning on it.
    WaitFailed(i32),
}

/// The receiving side of a service: subscriber plus listener.
///
/// All methods take `&self` (the counters are in `Cell`s) so that an `Input`
/// can be waited on and drained from the loop's callback at once.
pub struct Input<T>
where
    T: Debug + Copy + ZeroCopySend + HasHeader + 'static,
{
    service: &'static str,
    subscriber: Subscriber<Transport, T, ()>,
    /// None for a polled input
    /// ([`IpcNode::input_polled`](super::IpcNode::input_polled)).
    listener: Option<Listener<Transport>>,
    pubsub: PubSubFactory<Transport, T, ()>,
    event: EventFactory<Transport>,
    max_per_drain: usize,
    last: Cell<Option<(u32, u64)>>,
    counters: Cell<InputCounters>,
    /// The largest `origin_ns` received so far (0: none).
    newest_origin_ns: Cell<u64>,
}

impl<T> Debug for Input<T>
where
    T: Debug + Copy + ZeroCopySend + HasHeader + 'static,
{
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Input")
            .field("service", &self.service)
            .field("counters", &self.counters.get())
            .finish()
    }
}

impl<T> Input<T>
where
    T: Debug + Copy + ZeroCopySend + HasHeader + 'static,
{
    /// The port of `service` over its created subscriber of depth `buffer`
    /// and listener (None: polled), with nothing seen yet
    /// ([`super::IpcNode::input_with_buffer`], [`super::IpcNode::input_polled`]).
    pub(super) fn new(
        service: &'static str,
        subscriber: Subscriber<Transport, T, ()>,
        listener: Option<Listener<Transport>>,
        pubsub: PubSubFactory<Transport, T, ()>,
        event: EventFactory<Transport>,
        buffer: usize,
    ) -> Self {
        Input {
            service,
            subscriber,
            listener,
            pubsub,
            event,
            max_per_drain: 4 * buffer,
            last: Cell::new(None),
            counters: Cell::new(InputCounters::default()),
            newest_origin_ns: Cell::new(0),
        }
    }

    /// Drains the listener's pending events and receives every queued
    /// sample; returns the newest (`None` if there was none). Samples
    /// superseded within this drain are counted as skipped, gaps in the
    /// sequence numbers as overwritten. Never blocks, never allocates.
    ///
    /// At most four buffer depths of samples are taken per call, so a
    /// publisher flooding the service cannot hold the consumer here; what is
    /// left is taken at the next call.
    pub fn drain_latest(&self) -> Result<Option<T>, IpcError> {
        self.drain_valid(|_| true)
    }

    /// Like [`Self::drain_latest`], but every queued sample, oldest first,
    /// goes through `check` and the newest one it accepts is returned: a
    /// rejected sample (a foreign or broken publisher's) neither hides the
    /// valid ones queued before it nor enters the port's counters (sequence
    /// gaps and epochs are accounted over accepted samples only); the
    /// caller counts what it rejects. Accepted samples superseded within the
    /// drain are counted as skipped. Never blocks, never allocates.
    pub fn drain_valid(&self, mut check: impl FnMut(&T) -> bool) -> Result<Option<T>, IpcError> {
        let mut newest: Option<T> = None;
        let mut accepted = 0u64;
        self.drain_with(|c, value| {
            if !check(&value) {
                return;
            }
            accepted += 1;
            self.account(c, value.header().epoch, value.header().seq);
            newest = Some(value);
        })?;
        if accepted > 1 {
            let mut c = self.counters.get();
            c.skipped += accepted - 1;
            self.counters.set(c);
        }
        Ok(newest)
    }

    /// Drains the listener's pending events and hands *every* queued sample,
    /// oldest first, to `f` (for a consumer that needs them all, like the
    /// recorder; nothing is counted as skipped). `f` returns whether it took
    /// the sample; sequence gaps are counted as overwritten over taken
    /// samples only. Returns the number of samples received, at most four
    /// buffer depths per call (the rest is taken at the next call). Never
    /// blocks, never allocates.
    pub fn drain_each(&self, mut f: impl FnMut(T) -> bool) -> Result<usize, IpcError> {
        self.drain_with(|c, value| {
            let (epoch, seq) = (value.header().epoch, value.header().seq);
            if f(value) {
                self.account(c, epoch, seq);
            }
        })
    }

    /// Connects the subscriber to the publishers that appeared since its
    /// last call (a started or restarted process's), which iceoryx2 would
    /// otherwise do inside the next receive; its allocations are counted as
    /// iceoryx2's connect ([`crate::alloc_count::in_iceoryx2_connect`]).
    /// Every drain calls it first; a process calls it on its housekeeping
    /// tick for an input it drains rarely (the other chain's torque), so
    /// that the drain that needs it finds it connected. A failure is
    /// reported by the receive that follows (which tries again).
    pub fn connect(&self) {
        let _ = crate::alloc_count::in_iceoryx2_connect(|| self.subscriber.update_connections());
    }

    /// Receives at most four buffer depths of samples, each handed to `f`
    /// with the counters; counts received samples and empty drains.
    fn drain_with(&self, mut f: impl FnMut(&mut InputCounters, T)) -> Result<usize, IpcError> {
        self.consume_events()?;
        self.connect();
        let mut c = self.counters.get();
        let mut taken = 0usize;
        while taken < self.max_per_drain {
            let sample = match self.subscriber.receive() {
                Ok(Some(s)) => s,
                Ok(None) => break,
                Err(source) => {
                    self.counters.set(c);
                    return Err(IpcError::Receive {
                        service: self.service,
                        source,
                    });
                }
            };
            let value = *sample.payload();
            drop(sample);
            taken += 1;
            c.received += 1;
            let origin = value.header().origin_ns;
            if origin > self.newest_origin_ns.get() {
                self.newest_origin_ns.set(origin);
            }
            f(&mut c, value);
        }
        if taken == 0 {
            c.empty_drains += 1;
        }
        self.counters.set(c);
        Ok(taken)
    }

    fn account(&self, c: &mut InputCounters, epoch: u32, seq: u64) {
        match self.last.get() {
            Some((e, s)) if e == epoch => {
                if seq > s {
                    c.overwritten += seq - s - 1;
                    self.last.set(Some((epoch, seq)));
                } else {
                    c.out_of_order += 1;
                }
            }
            Some(_) => {
                c.epoch_changes += 1;
                self.last.set(Some((epoch, seq)));
            }
            None => self.last.set(Some((epoch, seq))),
        }
    }

    /// Consumes the listener's pending events without receiving samples.
    /// Every drain calls this first: notifications of the samples it takes
    /// would otherwise wake the next wait at once with nothing new (a
    /// `sem_trywait` and one counter per event id: no system call when
    /// none is pending).
    pub fn consume_events(&self) -> Result<(), IpcError> {
        let Some(listener) = &self.listener else {
            return Ok(());
        };
        listener
            .try_wait(|_| {})
            .map(|_| ())
            .map_err(|e| IpcError::Listen {
                service: self.service,
                reason: format!("{e:?}"),
            })
    }

    /// The counters so far.
    pub fn counters(&self) -> InputCounters {
        self.counters.get()
    }

    /// The service name.
    pub fn service(&self) -> &'static str {
        self.service
    }

    /// The listener, to wait on with [`wait_on_until`] (None for a polled
    /// input).
    pub fn listener(&self) -> Option<&Listener<Transport>> {
        self.listener.as_ref()
    }

    /// Blocks until a notification is pending on this input or
    /// CLOCK_MONOTONIC reaches `deadline_ns`, whichever is first
    /// ([`wait_on_until`] on this input's listener). Drain next.
    pub fn wait_until(&self, deadline_ns: u64) -> Waited {
        wait_on_until(self.listener.as_ref(), deadline_ns)
    }

    /// The publishers connected to this service now, read from the
    /// service's shared state.
    pub fn number_of_publishers(&self) -> usize {
        self.pubsub.dynamic_config().number_of_publishers()
    }

    /// The notifiers of this service's event now: publishers that can wake us.
    pub fn number_of_notifiers(&self) -> usize {
        self.event.dynamic_config().number_of_notifiers()
    }
}

/// Calls `drain` at once and after every notification on `listener` until
/// it returns true (it drains the inputs that notify this listener and says
/// whether it got what it waits for), CLOCK_MONOTONIC reaches
/// `deadline_ns`, or shutdown is requested; waits with [`wait_on_until`] in
/// between. The clock's wait for its commands: never busy, never late by a
/// jiffy.
///
/// Served early, it leaves the thread's alarm at `next_ns` (the deadline
/// of the caller's next wait, which then finds the alarm set and makes no
/// system call on its way: for the clock, between its publish and the
/// sensor's wake), or disarms it (`None`). `next_ns` must lie beyond
/// whatever the thread sleeps to meanwhile (the clock's next tick), or the
/// alarm interrupts that sleep.
pub fn serve_on_until(
    listener: Option<&Listener<Transport>>,
    deadline_ns: u64,
    next_ns: Option<u64>,
    mut drain: impl FnMut() -> bool,
) -> Served {
    loop {
        if drain() {
            // Not left at `deadline_ns`: it would interrupt whatever the
            // thread does then (the clock's own sleep to the next tick).
            let _ = match next_ns {
                Some(next) => alarm::arm_by(next, crate::clock::monotonic_ns()),
                None => alarm::disarm(),
            };
            return Served::Done;
        }
        if crate::shutdown::shutdown_requested() {
            let _ = alarm::disarm();
            return Served::Shutdown;
        }
        match wait_on_until(listener, deadline_ns) {
            Waited::Notified | Waited::Interrupted => {}
            Waited::Deadline => return Served::Deadline,
            Waited::Failed(code) => {
                crate::clock::sleep_until_ns(deadline_ns);
                return Served::WaitFailed(code);
            }
        }
    }
}

/// Blocks until `listener` is notified or CLOCK_MONOTONIC reaches
/// `deadline_ns`, whichever is first, to the resolution of a
/// high-resolution timer; `None` (a polled input) sleeps to the deadline.
/// The listener's pending events are consumed by the wait (the samples are
/// not: drain next).
///
/// A [`Transport`] listener waits in `sem_wait`, bounded by this thread's
/// [`alarm`] (armed at the deadline or up to [`alarm::REARM_SLACK_NS`]
/// before it: an early alarm returns [`Waited::Interrupted`] and the caller
/// waits again). A signal (SIGTERM, SIGCONT after a SIGSTOP) returns
/// [`Waited::Interrupted`] too.
pub fn wait_on_until(listener: Option<&Listener<Transport>>, deadline_ns: u64) -> Waited {
    use iceoryx2::port::listener::ListenerWaitError;
    let now = crate::clock::monotonic_ns();
    if now >= deadline_ns {
        return Waited::Deadline;
    }
    let Some(listener) = listener else {
        // Nothing can notify a polled input: just the deadline.
        return match crate::clock::sleep_until_ns(deadline_ns) {
            crate::clock::Wake::Interrupted => Waited::Interrupted,
            _ => Waited::Deadline,
        };
    };
    if let Err(errno) = alarm::arm_by(deadline_ns, now) {
        return Waited::Failed(errno);
    }
    match listener.blocking_wait(|_| {}) {
        Ok(_) => Waited::Notified,
        Err(ListenerWaitError::InterruptSignal) => {
            if crate::clock::monotonic_ns() >= deadline_ns {
                // The alarm fired: stop its repeats until the next wait.
                let _ = alarm::disarm();
                Waited::Deadline
            } else {
                Waited::Interrupted
            }
        }
        Err(_) => Waited::Failed(-1),
    }
}

/// Anything [`crate::cycle::run_loop`] can wait on: an [`Input`] of any
/// payload type.
pub trait Wakeable {
    /// The listener to wait on (None: a polled input, which cannot be
    /// waited on).
    fn wake_listener(&self) -> Option<&Listener<Transport>>;
    /// The service name, for messages.
    fn wake_service(&self) -> &'static str;
    /// The largest `origin_ns` of the samples received so far (0: none):
    /// what a phase-polled loop locks its polls to.
    fn newest_origin_ns(&self) -> u64;
}

impl<T> Wakeable for Input<T>
where
    T: Debug + Copy + ZeroCopySend + HasHeader + 'static,
{
    fn wake_listener(&self) -> Option<&Listener<Transport>> {
        self.listener.as_ref()
    }
    fn wake_service(&self) -> &'static str {
        self.service
    }
    fn newest_origin_ns(&self) -> u64 {
        self.newest_origin_ns.get()
    }
}
