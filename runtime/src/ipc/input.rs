//! [`Input`]: the receiving side of a service, subscriber plus listener;
//! its drains with their counting, and its waits to an absolute deadline
//! ([`Input::wait_until`], [`Input::serve_until`]); [`Wakeable`], what
//! [`crate::cycle::run_loop`] waits on.

use std::cell::Cell;
use std::fmt::Debug;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::{ipc, PortFactory, ZeroCopySend};
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use shared_types::HasHeader;

use super::{InputCounters, IpcError};

/// How [`Input::wait_until`] returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Waited {
    /// A notification is pending.
    Notified,
    /// The deadline passed first.
    Deadline,
    /// A signal interrupted the wait: check for shutdown, then wait again.
    Interrupted,
    /// `ppoll` failed with this errno (do not retry in a loop).
    Failed(i32),
}

/// How [`Input::serve_until`] ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Served {
    /// The drain reported that it got what it waited for.
    Done,
    /// The deadline came first.
    Deadline,
    /// Shutdown was requested.
    Shutdown,
    /// `ppoll` failed with this errno; the call slept to the deadline
    /// instead of spinning on it.
    WaitFailed(i32),
}

/// The receiving side of a service: subscriber plus listener.
///
/// All methods take `&self` (the counters are in `Cell`s) so that an `Input`
/// can be attached to a WaitSet and drained from its callback at once.
pub struct Input<T>
where
    T: Debug + Copy + ZeroCopySend + HasHeader + 'static,
{
    service: &'static str,
    subscriber: Subscriber<ipc::Service, T, ()>,
    /// None for a polled input
    /// ([`IpcNode::input_polled`](super::IpcNode::input_polled)).
    listener: Option<Listener<ipc::Service>>,
    pubsub: PubSubFactory<ipc::Service, T, ()>,
    event: EventFactory<ipc::Service>,
    max_per_drain: usize,
    last: Cell<Option<(u32, u64)>>,
    counters: Cell<InputCounters>,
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
        subscriber: Subscriber<ipc::Service, T, ()>,
        listener: Option<Listener<ipc::Service>>,
        pubsub: PubSubFactory<ipc::Service, T, ()>,
        event: EventFactory<ipc::Service>,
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

    /// Receives at most four buffer depths of samples, each handed to `f`
    /// with the counters; counts received samples and empty drains.
    fn drain_with(&self, mut f: impl FnMut(&mut InputCounters, T)) -> Result<usize, IpcError> {
        self.consume_events()?;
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
    /// A WaitSet wakes again at once for a listener whose events are left
    /// unconsumed (a busy loop), so [`crate::cycle::run_loop`] calls this on
    /// every wake of this input before calling back.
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

    /// The listener, to attach to a WaitSet of one's own (None for a polled
    /// input).
    pub fn listener(&self) -> Option<&Listener<ipc::Service>> {
        self.listener.as_ref()
    }

    /// Calls `drain` at once and after every notification until it returns
    /// true (it drains this input and says whether it got what it waits
    /// for), CLOCK_MONOTONIC reaches `deadline_ns`, or shutdown is
    /// requested; waits with [`Self::wait_until`] in between. The clock's
    /// wait for its command: never busy, never late by a jiffy.
    pub fn serve_until(&self, deadline_ns: u64, drain: impl FnMut() -> bool) -> Served {
        serve_any_until(&[self.listener.as_ref()], deadline_ns, drain)
    }

    /// Blocks until a notification is pending on this input or
    /// CLOCK_MONOTONIC reaches `deadline_ns`, whichever is first
    /// ([`wait_any_until`] on this one input). Consumes nothing: drain next.
    pub fn wait_until(&self, deadline_ns: u64) -> Waited {
        wait_any_until(&[self.listener.as_ref()], deadline_ns)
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

/// Calls `drain` at once and after every notification on any of
/// `listeners` until it returns true (it drains the inputs and says whether
/// it got what it waits for), CLOCK_MONOTONIC reaches `deadline_ns`, or
/// shutdown is requested; waits with [`wait_any_until`] in between. The
/// clock's wait for its commands: never busy, never late by a jiffy.
pub fn serve_any_until(
    listeners: &[Option<&Listener<ipc::Service>>],
    deadline_ns: u64,
    mut drain: impl FnMut() -> bool,
) -> Served {
    loop {
        if drain() {
            return Served::Done;
        }
        if crate::shutdown::shutdown_requested() {
            return Served::Shutdown;
        }
        match wait_any_until(listeners, deadline_ns) {
            Waited::Notified | Waited::Interrupted => {}
            Waited::Deadline => return Served::Deadline,
            Waited::Failed(errno) => {
                crate::clock::sleep_until_ns(deadline_ns);
                return Served::WaitFailed(errno);
            }
        }
    }
}

/// Blocks until a notification is pending on any of `listeners` (at most
/// four; `None`s are skipped) or CLOCK_MONOTONIC reaches `deadline_ns`,
/// whichever is first, to the resolution of a high-resolution timer.
/// Consumes nothing: drain next.
///
/// iceoryx2 0.10's own timed waits are coarse: `Listener::timed_wait`
/// sets `SO_RCVTIMEO`, which the kernel rounds up to whole jiffies (4 ms
/// at HZ 250), and the WaitSet rounds up to whole milliseconds. The
/// clock of the stack cannot wait like that for a command that may not
/// come, so this waits with `ppoll(2)` on the listeners' sockets.
#[allow(unsafe_code)]
pub fn wait_any_until(listeners: &[Option<&Listener<ipc::Service>>], deadline_ns: u64) -> Waited {
    use iceoryx2_bb_posix::file_descriptor::FileDescriptorBased;
    let now = crate::clock::monotonic_ns();
    if now >= deadline_ns {
        return Waited::Deadline;
    }
    let mut pfds = [libc::pollfd {
        fd: -1,
        events: libc::POLLIN,
        revents: 0,
    }; 4];
    let mut n = 0usize;
    for l in listeners.iter().flatten().take(pfds.len()) {
        // SAFETY: the descriptor is the listener's own and lives as long as
        // the listener; it is only polled, never closed or read here.
        pfds[n].fd = unsafe { l.file_descriptor().native_handle() };
        n += 1;
    }
    if n == 0 {
        // Nothing can notify a polled input: just the deadline.
        return match crate::clock::sleep_until_ns(deadline_ns) {
            crate::clock::Wake::Interrupted => Waited::Interrupted,
            _ => Waited::Deadline,
        };
    }
    let left = deadline_ns - now;
    let ts = libc::timespec {
        tv_sec: (left / 1_000_000_000) as libc::time_t,
        tv_nsec: (left % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: `n` valid pollfds, a valid timespec, no signal mask change.
    let r = unsafe { libc::ppoll(pfds.as_mut_ptr(), n as libc::nfds_t, &ts, std::ptr::null()) };
    match r {
        n if n > 0 => Waited::Notified,
        0 => Waited::Deadline,
        _ => match std::io::Error::last_os_error().raw_os_error() {
            Some(libc::EINTR) => Waited::Interrupted,
            e => Waited::Failed(e.unwrap_or(0)),
        },
    }
}

/// Anything [`crate::cycle::run_loop`] can wait on: an [`Input`] of any
/// payload type.
pub trait Wakeable {
    /// The listener to attach (None: a polled input, which cannot be
    /// waited on).
    fn wake_listener(&self) -> Option<&Listener<ipc::Service>>;
    /// Consume the pending events of that listener.
    fn consume_wake_events(&self) -> Result<(), IpcError>;
    /// The service name, for messages.
    fn wake_service(&self) -> &'static str;
}

impl<T> Wakeable for Input<T>
where
    T: Debug + Copy + ZeroCopySend + HasHeader + 'static,
{
    fn wake_listener(&self) -> Option<&Listener<ipc::Service>> {
        self.listener.as_ref()
    }
    fn consume_wake_events(&self) -> Result<(), IpcError> {
        self.consume_events()
    }
    fn wake_service(&self) -> &'static str {
        self.service
    }
}
