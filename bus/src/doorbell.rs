//! A member's doorbell: a futex word in a shared-memory page of its own,
//! beside the member's iceoryx2 inbox (DESIGN.md §8). Samples stay iceoryx2's
//! (zero-copy); only the wake-up is ours, because iceoryx2 0.10's event costs
//! eight syscalls per wake-up (a unix datagram and its socket options) where a
//! futex costs one on each side, and none at all when the receiver is awake.
//!
//! # The protocol
//!
//! A page holds one [`Slot`]: `seq`, bumped by every ring (the futex word);
//! `sleepers`, how many processes wait on it now; `count`, the messages sent
//! *counted*; `target`, the count at which a counted message rings.
//!
//! - **Ring** (after publishing): `seq += 1`; if anyone sleeps, `futex_wake`.
//! - **Counted ring**: `count += 1`; ring only when `count` reached `target`.
//!   The owner sets `target = count + n` before it sleeps, `n` being the
//!   counted messages it still awaits: of a step's dones only the last rings.
//! - **Wait**: read `seq`, publish the target, look into the inbox, and only
//!   if it is empty `futex_wait(seq, seen)`, which returns at once if `seq`
//!   moved since it was read. No wake-up is lost: a ring after the read of
//!   `seq` makes the wait return; a message published before it is found by
//!   the look into the inbox; and a counted message that read the old target
//!   and did not ring was published before the look (the SeqCst fences on
//!   both sides order the target's store and load against the inbox).
//! - A counted message that is not awaited (a repeat, an early one) only
//!   rings sooner; a target too high (a message that came another way) costs
//!   one poll period, never a hang: waits always have a timeout.
//!
//! # Safety
//!
//! The only `unsafe` of the crate is here, in two places: mapping the page,
//! and a signal handler that rings. The argument:
//!
//! - The page is `MAP_SHARED` of a file of exactly [`PAGE`] bytes (checked
//!   before mapping; the creator sizes it before anyone can open it, since
//!   it is created `O_EXCL` and its size checked by openers), so every byte
//!   of the [`Slot`] is mapped for as long as the [`Mapping`] lives, and it
//!   is unmapped only when the last `Arc` to it is dropped.
//! - The slot is only ever accessed through atomics (`AtomicU32` has the
//!   size and alignment of `u32`, the page is page-aligned), by any number
//!   of processes at once: that is what atomics are for. A fresh page is
//!   zero, a valid state of every field.
//! - The file is its owner's only (mode 0600, `O_NOFOLLOW`); a process of
//!   the same user that truncated it could make an access fault (SIGBUS),
//!   as it could with any of iceoryx2's segments.
//! - The signal handler does three atomic operations and the `futex` system
//!   call, all async-signal-safe; it allocates nothing and takes no lock.

#![allow(unsafe_code)]

use std::fs::{File, OpenOptions};
use std::io;
use std::os::unix::fs::OpenOptionsExt as _;
use std::path::Path;
use std::ptr::NonNull;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering, fence};
use std::time::Duration;

use rustix::mm::{MapFlags, ProtFlags};
use rustix::thread::futex;

/// The size of a doorbell's file and mapping.
pub const PAGE: usize = 4096;

/// One doorbell, as it lies in shared memory.
#[repr(C)]
struct Slot {
    /// Bumped by every ring: the futex word.
    seq: AtomicU32,
    /// Processes waiting on `seq` now.
    sleepers: AtomicU32,
    /// Counted messages so far (wrapping).
    count: AtomicU32,
    /// The count at which a counted message rings (wrapping).
    target: AtomicU32,
    /// Gateways standing in for the member (it is on another host): a ring
    /// then also rings its iceoryx2 event, which is what they wait on.
    proxied: AtomicU32,
}

/// A mapped page; unmapped when dropped.
struct Mapping {
    slot: NonNull<Slot>,
    /// Raised by this process's signal handlers when they ring (process-local).
    signalled: AtomicBool,
}

// SAFETY: the mapping is shared memory accessed only through atomics (see
// the module's safety argument): any thread may use it.
unsafe impl Send for Mapping {}
// SAFETY: as above.
unsafe impl Sync for Mapping {}

impl Mapping {
    fn of(file: &File) -> io::Result<Self> {
        let len = file.metadata()?.len();
        if len != PAGE as u64 {
            return Err(io::Error::new(
                io::ErrorKind::InvalidData,
                format!("a doorbell is {PAGE} bytes, this file {len}"),
            ));
        }
        // SAFETY: a new shared mapping of the whole file, which is PAGE bytes
        // long (checked above), at an address of the kernel's choosing.
        let ptr = unsafe {
            rustix::mm::mmap(std::ptr::null_mut(), PAGE, ProtFlags::READ | ProtFlags::WRITE, MapFlags::SHARED, file, 0)
        }?;
        let slot = NonNull::new(ptr.cast::<Slot>()).ok_or_else(|| io::Error::other("mmap returned null"))?;
        Ok(Self { slot, signalled: AtomicBool::new(false) })
    }

    fn slot(&self) -> &Slot {
        // SAFETY: the page is mapped while `self` lives, page-aligned, and the
        // Slot is made of atomics only (the module's safety argument).
        unsafe { self.slot.as_ref() }
    }
}

impl Drop for Mapping {
    fn drop(&mut self) {
        // SAFETY: the page was mapped by `of` with this length, and no
        // reference into it outlives `self` (they borrow from it).
        let _ = unsafe { rustix::mm::munmap(self.slot.as_ptr().cast(), PAGE) };
    }
}

/// How a wait on a doorbell ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Woken {
    /// It rang (or had rung since `seq` was read).
    Rung,
    /// The timeout passed.
    TimedOut,
    /// A signal interrupted the wait.
    Interrupted,
}

/// A handle to one member's doorbell (cheap to clone: the mapping is shared).
#[derive(Clone)]
pub struct Doorbell {
    map: Arc<Mapping>,
}

impl std::fmt::Debug for Doorbell {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let s = self.map.slot();
        f.debug_struct("Doorbell")
            .field("seq", &s.seq.load(Ordering::Relaxed))
            .field("sleepers", &s.sleepers.load(Ordering::Relaxed))
            .field("count", &s.count.load(Ordering::Relaxed))
            .field("target", &s.target.load(Ordering::Relaxed))
            .finish()
    }
}

impl Doorbell {
    /// Creates the doorbell file at `path` (owner-only, refusing one that
    /// exists) and maps it.
    pub fn create(path: &Path) -> io::Result<Self> {
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .create_new(true)
            .mode(0o600)
            .custom_flags(rustix::fs::OFlags::NOFOLLOW.bits() as i32)
            .open(path)?;
        file.set_len(PAGE as u64)?;
        Ok(Self { map: Arc::new(Mapping::of(&file)?) })
    }

    /// Maps the doorbell file at `path`, made by [`Doorbell::create`].
    pub fn open(path: &Path) -> io::Result<Self> {
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .custom_flags(rustix::fs::OFlags::NOFOLLOW.bits() as i32)
            .open(path)?;
        Ok(Self { map: Arc::new(Mapping::of(&file)?) })
    }

    fn slot(&self) -> &Slot {
        self.map.slot()
    }

    /// Rings: whoever waits on it wakes (call it after publishing).
    pub fn ring(&self) {
        ring(self.slot());
    }

    /// Counts a message, and rings if it is the last the owner awaits
    /// ([`Doorbell::expect`]).
    pub fn ring_counted(&self) {
        let s = self.slot();
        // The message was published before: ordered against the owner's
        // store of the target and its look into the inbox (module docs).
        fence(Ordering::SeqCst);
        let count = s.count.fetch_add(1, Ordering::SeqCst).wrapping_add(1);
        let target = s.target.load(Ordering::SeqCst);
        if count.wrapping_sub(target) as i32 >= 0 {
            ring(s);
        }
    }

    /// The ring sequence now: read it before looking into the inbox, and
    /// wait with it.
    pub fn seq(&self) -> u32 {
        self.slot().seq.load(Ordering::SeqCst)
    }

    /// The owner awaits `n` more counted messages: only the one that
    /// completes them rings. 0 makes every counted message ring. Call it
    /// after [`Doorbell::seq`] and before looking into the inbox.
    pub fn expect(&self, n: u32) {
        let s = self.slot();
        let target = s.count.load(Ordering::SeqCst).wrapping_add(n);
        s.target.store(target, Ordering::SeqCst);
        fence(Ordering::SeqCst);
    }

    /// Sleeps until a ring after `seen` (at once if there was one), the
    /// timeout, or a signal.
    pub fn wait(&self, seen: u32, timeout: Duration) -> Woken {
        let s = self.slot();
        s.sleepers.fetch_add(1, Ordering::SeqCst);
        let ts = futex::Timespec {
            tv_sec: timeout.as_secs().min(i64::MAX as u64) as i64,
            tv_nsec: i64::from(timeout.subsec_nanos()),
        };
        let r = futex::wait(&s.seq, futex::Flags::empty(), seen, Some(&ts));
        s.sleepers.fetch_sub(1, Ordering::SeqCst);
        match r {
            Ok(()) => Woken::Rung,
            Err(rustix::io::Errno::AGAIN) => Woken::Rung,
            Err(rustix::io::Errno::TIMEDOUT) => Woken::TimedOut,
            Err(_) => Woken::Interrupted,
        }
    }

    /// Whether a gateway stands in for the owner ([`Doorbell::stand_in`]).
    pub fn proxied(&self) -> bool {
        self.slot().proxied.load(Ordering::SeqCst) > 0
    }

    /// Says, until the guard is dropped, that a gateway stands in for the
    /// owner: senders then ring its iceoryx2 event too. Call it before
    /// subscribing to the owner's inbox.
    pub fn stand_in(&self) -> StandIn {
        self.slot().proxied.fetch_add(1, Ordering::SeqCst);
        StandIn(self.clone())
    }

    /// Whether one of this process's signal handlers rang since the last
    /// call (a wait that a signal ended without a message should hand
    /// control back, so that the caller looks at why).
    pub fn take_signal(&self) -> bool {
        self.map.signalled.swap(false, Ordering::SeqCst)
    }

    /// Rings this doorbell whenever the process receives `signal` (SIGCHLD
    /// for the orchestrator, whose wait a child's death is to end at once;
    /// SIGTERM for a role). The handler stays until [`Ringer`] is dropped.
    pub fn ring_on_signal(&self, signal: i32) -> io::Result<Ringer> {
        let map = Arc::clone(&self.map);
        // SAFETY: the action only rings (two atomic operations and a futex
        // wake, async-signal-safe: the module's safety argument), and owns
        // the mapping it rings, which therefore lives as long as the handler.
        let id = unsafe {
            signal_hook::low_level::register(signal, move || {
                map.signalled.store(true, Ordering::SeqCst);
                ring(map.slot());
            })
        }?;
        Ok(Ringer(id))
    }
}

fn ring(s: &Slot) {
    s.seq.fetch_add(1, Ordering::SeqCst);
    fence(Ordering::SeqCst);
    if s.sleepers.load(Ordering::SeqCst) > 0 {
        let _ = futex::wake(&s.seq, futex::Flags::empty(), i32::MAX as u32);
    }
}

/// A gateway standing in for a doorbell's owner ([`Doorbell::stand_in`]).
#[derive(Debug)]
pub struct StandIn(Doorbell);

impl Drop for StandIn {
    fn drop(&mut self) {
        self.0.slot().proxied.fetch_sub(1, Ordering::SeqCst);
    }
}

/// A signal handler that rings a doorbell; removed when dropped.
#[derive(Debug)]
pub struct Ringer(signal_hook::SigId);

impl Drop for Ringer {
    fn drop(&mut self) {
        signal_hook::low_level::unregister(self.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bell_path(name: &str) -> std::path::PathBuf {
        std::path::PathBuf::from(crate::ipc::SHM).join(format!("tltest{}_{name}", std::process::id()))
    }

    /// A doorbell and a second mapping of it, as another process has it
    /// (its file already removed: nothing is left behind).
    fn pair(name: &str) -> (Doorbell, Doorbell) {
        let path = bell_path(name);
        let bell = Doorbell::create(&path).unwrap();
        let other = Doorbell::open(&path).unwrap();
        std::fs::remove_file(&path).unwrap();
        (bell, other)
    }

    /// Guards the wake-up: a ring from another thread wakes a waiter, a ring
    /// before the wait makes it return at once, and a quiet timeout says so.
    #[test]
    fn rings_wake_and_timeouts_say_so() {
        let (bell, other) = pair("rings");
        let seen = bell.seq();
        assert_eq!(bell.wait(seen, Duration::from_millis(5)), Woken::TimedOut);
        other.ring();
        assert_eq!(bell.wait(seen, Duration::from_secs(5)), Woken::Rung, "a ring before the wait is not lost");
        let seen = bell.seq();
        let t = std::thread::spawn(move || other.ring());
        assert_eq!(bell.wait(seen, Duration::from_secs(5)), Woken::Rung);
        t.join().unwrap();
    }

    /// Guards the counted ring: of n awaited messages only the last rings,
    /// and with nothing awaited every counted message rings.
    #[test]
    fn only_the_last_awaited_message_rings() {
        let (bell, other) = pair("counted");
        let seen = bell.seq();
        bell.expect(3);
        other.ring_counted();
        other.ring_counted();
        assert_eq!(bell.seq(), seen, "the first two of three do not ring");
        other.ring_counted();
        assert_ne!(bell.seq(), seen, "the third does");
        bell.expect(0);
        let seen = bell.seq();
        other.ring_counted();
        assert_ne!(bell.seq(), seen, "with nothing awaited, each rings");
    }

    /// Guards the stand-in flag: raised while a gateway's guard lives, by
    /// every guard, and lowered when the last is dropped.
    #[test]
    fn a_stand_in_is_seen_while_it_lasts() {
        let (bell, other) = pair("proxied");
        assert!(!other.proxied());
        let (a, b) = (bell.stand_in(), bell.stand_in());
        assert!(other.proxied());
        drop(a);
        assert!(other.proxied());
        drop(b);
        assert!(!other.proxied());
    }

    /// Guards the file: a doorbell is its owner's only, an existing file is
    /// not taken over, and a file of the wrong size is refused, not mapped.
    #[test]
    fn files_are_private_and_checked() {
        use std::os::unix::fs::PermissionsExt as _;
        let path = bell_path("file");
        let _bell = Doorbell::create(&path).unwrap();
        assert_eq!(std::fs::metadata(&path).unwrap().permissions().mode() & 0o777, 0o600);
        assert_eq!(Doorbell::create(&path).unwrap_err().kind(), io::ErrorKind::AlreadyExists);
        std::fs::write(&path, b"short").unwrap();
        let e = Doorbell::open(&path).unwrap_err();
        assert!(e.to_string().contains("4096 bytes"), "{e}");
        std::fs::remove_file(&path).unwrap();
    }

    /// Guards the signal path: a signal to the process rings the bell (the
    /// orchestrator's wait ends when a child dies, whatever SA_RESTART does).
    #[test]
    fn a_signal_rings() {
        let path = bell_path("signal");
        let bell = Doorbell::create(&path).unwrap();
        std::fs::remove_file(&path).unwrap();
        let _ringer = bell.ring_on_signal(signal_hook::consts::SIGUSR2).unwrap();
        let seen = bell.seq();
        assert!(!bell.take_signal());
        signal_hook::low_level::raise(signal_hook::consts::SIGUSR2).unwrap();
        assert_eq!(bell.wait(seen, Duration::from_secs(5)), Woken::Rung);
        assert!(bell.take_signal(), "the ring is told from a message's");
        assert!(!bell.take_signal());
    }
}
