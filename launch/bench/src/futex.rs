//! The chain floor of `stillwater bench`: the stack's five processes, with
//! its placement and priorities, passing each cycle along by the cheapest
//! wake-up Linux has between processes, a futex in shared memory. No
//! iceoryx2, no sample, no work: a word and two time stamps per hop. What
//! the stack's end-to-end latency would be if each hop cost only the
//! scheduler's wake-up and switch; the stack is judged against it
//! (`floor_ratio_p50`, `floor_ratio_p99` in bench.json). It is the floor
//! to measure against, not a transport.
//!
//! The file (`/dev/shm/PREFIXfutex-chain`, made by the bench, removed
//! after) holds one slot per hop: slot `i` is the input of stage `i`
//! (1 sensor ... 4 allocator), slot 5 the clock's return, each with its
//! futex word (the cycle, +1), the cycle's origin and the hop's own send
//! time. The clock wakes on absolute 1 kHz deadlines like the stack's, at
//! the same phase (`runtime::clock::first_tick_after`).

use std::fs::OpenOptions;
use std::os::fd::AsRawFd;
use std::path::Path;
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};

/// The hops' slots, one cache line each.
#[repr(C, align(64))]
pub struct Slot {
    /// The futex word: the last cycle sent, +1 (0: none yet).
    pub word: AtomicU32,
    _pad: u32,
    /// The cycle's origin (the clock's wake-up, CLOCK_MONOTONIC ns).
    pub origin_ns: AtomicU64,
    /// When this hop was sent.
    pub sent_ns: AtomicU64,
}

/// The file's layout: slot 0 unused, 1..=4 the stages' inputs, 5 the clock's.
#[repr(C)]
pub struct Slots {
    pub slot: [Slot; 6],
}

/// The file's size.
pub const SIZE: usize = std::mem::size_of::<Slots>();

/// The shared slots, mapped.
pub struct Mapped {
    ptr: *mut libc::c_void,
}

impl Mapped {
    /// Maps `path` (made by [`create`]).
    pub fn open(path: &Path) -> std::io::Result<Mapped> {
        let f = OpenOptions::new().read(true).write(true).open(path)?;
        if (f.metadata()?.len() as usize) < SIZE {
            return Err(std::io::Error::other(format!(
                "{} is smaller than the chain's {SIZE} bytes",
                path.display()
            )));
        }
        // SAFETY: a shared read-write mapping of SIZE bytes of an open file
        // at least that long; the pointer is checked before use.
        let ptr = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                SIZE,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED,
                f.as_raw_fd(),
                0,
            )
        };
        if ptr == libc::MAP_FAILED {
            return Err(std::io::Error::last_os_error());
        }
        Ok(Mapped { ptr })
    }

    /// The slots.
    pub fn slots(&self) -> &Slots {
        // SAFETY: the mapping is SIZE bytes, page-aligned (so aligned for
        // Slots), lives as long as `self`, and all-zero bytes (a new
        // file) are valid atomics; every access goes through atomics.
        unsafe { &*(self.ptr as *const Slots) }
    }
}

impl Drop for Mapped {
    fn drop(&mut self) {
        // SAFETY: unmaps exactly the mapping made in `open`.
        unsafe {
            libc::munmap(self.ptr, SIZE);
        }
    }
}

/// Makes the zeroed file of the chain.
pub fn create(path: &Path) -> std::io::Result<()> {
    let f = OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(true)
        .open(path)?;
    f.set_len(SIZE as u64)
}

/// Waits while `word` holds `expected`, at most `timeout_ns` (a shared,
/// not private, futex: the waker is another process).
pub fn wait(word: &AtomicU32, expected: u32, timeout_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (timeout_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (timeout_ns % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: FUTEX_WAIT reads the word at a valid address and sleeps; the
    // timespec lives across the call. EAGAIN/EINTR/ETIMEDOUT are answers.
    unsafe {
        libc::syscall(
            libc::SYS_futex,
            word.as_ptr(),
            libc::FUTEX_WAIT,
            expected,
            &ts as *const libc::timespec,
        );
    }
}

/// Wakes one waiter of `word`.
pub fn wake(word: &AtomicU32) {
    // SAFETY: FUTEX_WAKE on a valid address.
    unsafe {
        libc::syscall(libc::SYS_futex, word.as_ptr(), libc::FUTEX_WAKE, 1);
    }
}

/// Sends cycle `word` on `slot` with `origin_ns`, stamped `now_ns`.
pub fn send(slot: &Slot, word: u32, origin_ns: u64, now_ns: u64) {
    slot.origin_ns.store(origin_ns, Ordering::Relaxed);
    slot.sent_ns.store(now_ns, Ordering::Relaxed);
    slot.word.store(word, Ordering::Release);
    wake(&slot.word);
}

/// Waits until `slot` holds a word other than `last`, or `until` returns
/// true (checked every `poll_ns` of waiting); the new word, if any.
pub fn receive(
    slot: &Slot,
    last: u32,
    poll_ns: u64,
    mut until: impl FnMut() -> bool,
) -> Option<u32> {
    loop {
        let w = slot.word.load(Ordering::Acquire);
        if w != last {
            return Some(w);
        }
        if until() {
            return None;
        }
        wait(&slot.word, last, poll_ns);
    }
}
