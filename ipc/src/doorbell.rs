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
//! # The life word
//!
//! The page also holds `life`, a robust futex (futex(2), "robust futexes"):
//! a member process holds it from a thread of its own ([`Doorbell::hold_life`]),
//! which stores its thread id there and registers the word with the kernel
//! by `set_robust_list(2)`. When that thread ends — its process killed, or
//! exiting — the kernel marks the word `FUTEX_OWNER_DIED` and wakes a
//! waiter, and it does so at the very start of the exit, before it unmaps
//! the process's memory, which is what `SIGCHLD` waits for (on this
//! machine 0.2–1.2 ms: `docs/processes.md`). The orchestrator's watcher
//! ([`Doorbell::watch_life`]) sets `FUTEX_WAITERS` and sleeps on the word;
//! the supervisor zeroes it ([`Doorbell::reset_life`]) before it starts the
//! member's next process, so an end seen is always the current one's.
//!
//! # Safety
//!
//! The only `unsafe` of the crate is here, in three places: mapping the
//! page, a signal handler that rings, and registering the life word with
//! the kernel. The argument:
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
//! - The robust list registered for the life thread is the kernel's ABI
//!   (`struct robust_list_head` of linux/futex.h): a head and one entry,
//!   leaked so that they live as long as the thread, the entry's futex word
//!   inside a mapping the thread keeps (it never ends before its process).
//!   The kernel reads the list, and writes the word, only when that thread
//!   ends. It replaces glibc's list for that thread only, which locks no
//!   mutex (it parks for good).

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
    /// The member process's life: the thread id of its life thread, with
    /// the kernel's `FUTEX_WAITERS` and `FUTEX_OWNER_DIED` bits (module docs).
    life: AtomicU32,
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
            .field("life", &s.life.load(Ordering::Relaxed))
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
        let r = futex::wait(&s.seq, futex::Flags::empty(), seen, Some(&timespec(timeout)));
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

/// What [`Doorbell::watch_life`] saw of the life word.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Life {
    /// No process holds it (yet).
    Unheld,
    /// A process holds it.
    Held,
    /// Its holder has ended: the kernel marked it.
    Ended,
}

/// The kernel's `struct robust_list` (linux/futex.h).
#[repr(C)]
struct RobustList {
    next: *mut RobustList,
}

/// The kernel's `struct robust_list_head` (linux/futex.h).
#[repr(C)]
struct RobustListHead {
    list: RobustList,
    futex_offset: libc::c_long,
    list_op_pending: *mut RobustList,
}

impl Doorbell {
    /// Holds the owner's life word until this process ends (module docs):
    /// a thread of its own stores its id there and registers the word as a
    /// robust futex. Returns once the word is held. Call it once per process.
    pub fn hold_life(&self) -> io::Result<()> {
        let map = Arc::clone(&self.map);
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::Builder::new().name("life".into()).stack_size(64 * 1024).spawn(move || {
            let held = hold(map.slot());
            let ok = held.is_ok();
            let _ = tx.send(held);
            if !ok {
                return;
            }
            // The thread, and with it the hold, lasts as long as the process.
            loop {
                std::thread::park();
            }
        })?;
        rx.recv().map_err(|_| io::Error::other("the life thread ended before it held the word"))?
    }

    /// Marks the life word unheld: before the owner's next process starts
    /// (the last one has been waited for), so that its end is not taken for
    /// the next one's.
    pub fn reset_life(&self) {
        self.slot().life.store(0, Ordering::SeqCst);
    }

    /// Waits up to `timeout` for the life word's holder to end (or to take
    /// it, if no one holds it yet), and says what it saw. Only one watcher
    /// per word: the kernel wakes one.
    pub fn watch_life(&self, timeout: Duration) -> Life {
        let w = &self.slot().life;
        let mut v = w.load(Ordering::SeqCst);
        if v & libc::FUTEX_OWNER_DIED != 0 {
            return Life::Ended;
        }
        if v & libc::FUTEX_TID_MASK != 0 && v & libc::FUTEX_WAITERS == 0 {
            // Tell the kernel that someone waits; the holder's end races
            // this (the kernel's own compare-and-exchange): look again.
            match w.compare_exchange(v, v | libc::FUTEX_WAITERS, Ordering::SeqCst, Ordering::SeqCst) {
                Ok(_) => v |= libc::FUTEX_WAITERS,
                Err(now) => return if now & libc::FUTEX_OWNER_DIED != 0 { Life::Ended } else { life_of(now) },
            }
        }
        let ts = timespec(timeout);
        let _ = futex::wait(w, futex::Flags::empty(), v, Some(&ts));
        life_of(w.load(Ordering::SeqCst))
    }

    /// Wakes the life word's watcher (one that is to stop looks at why).
    pub fn wake_life_watcher(&self) {
        let _ = futex::wake(&self.slot().life, futex::Flags::empty(), i32::MAX as u32);
    }

    /// Rings as this process's signal handlers do: the owner's wait ends
    /// and hands control back ([`Doorbell::take_signal`]), so that it looks
    /// at why (a watcher saw a member end).
    pub fn alert(&self) {
        self.map.signalled.store(true, Ordering::SeqCst);
        ring(self.slot());
    }
}

fn life_of(v: u32) -> Life {
    if v & libc::FUTEX_OWNER_DIED != 0 {
        Life::Ended
    } else if v & libc::FUTEX_TID_MASK != 0 {
        Life::Held
    } else {
        Life::Unheld
    }
}

/// `timeout` as the kernel takes it (one beyond its range as the longest).
fn timespec(timeout: Duration) -> futex::Timespec {
    futex::Timespec::try_from(timeout).unwrap_or(futex::Timespec { tv_sec: i64::MAX, tv_nsec: 0 })
}

/// Makes the calling thread the holder of `slot`'s life word: registers it
/// with the kernel, stores the thread's id, and wakes a watcher waiting for
/// it to be held.
fn hold(slot: &Slot) -> io::Result<()> {
    let head = Box::leak(Box::new(RobustListHead {
        list: RobustList { next: std::ptr::null_mut() },
        futex_offset: 0,
        list_op_pending: std::ptr::null_mut(),
    }));
    let entry: *mut RobustList = Box::leak(Box::new(RobustList { next: &raw mut head.list }));
    head.list.next = entry;
    // The kernel finds the word at the entry's address plus the offset.
    head.futex_offset = ((&raw const slot.life) as isize - entry as isize) as libc::c_long;
    // SAFETY: the head and its one entry are leaked (they live for good),
    // the list is circular as the ABI wants (the entry's next is the head),
    // and the word the offset points at is in a mapping the calling thread
    // keeps for as long as it lives (the module's safety argument).
    let r = unsafe { libc::syscall(libc::SYS_set_robust_list, std::ptr::from_mut(head), size_of::<RobustListHead>()) };
    if r != 0 {
        return Err(io::Error::last_os_error());
    }
    let tid = rustix::thread::gettid().as_raw_nonzero().get() as u32;
    slot.life.store(tid & libc::FUTEX_TID_MASK, Ordering::SeqCst);
    let _ = futex::wake(&slot.life, futex::Flags::empty(), i32::MAX as u32);
    Ok(())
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
        std::path::PathBuf::from(crate::SHM).join(format!("tltest{}_{name}", std::process::id()))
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

    /// Guards the life word's protocol with a thread as the holder: unheld
    /// at first, held while the thread lives, marked by the kernel when it
    /// ends (and the watcher woken), unheld again once reset.
    #[test]
    fn a_holder_that_ends_is_seen_by_its_watcher() {
        let (bell, other) = pair("life");
        // The holder's mapping outlives the holder (as the life thread's
        // does): a word unmapped before its thread ends is not marked.
        let holder = other.clone();
        assert_eq!(bell.watch_life(Duration::from_millis(5)), Life::Unheld);
        let (held_tx, held_rx) = std::sync::mpsc::channel();
        let (go_tx, go_rx) = std::sync::mpsc::channel::<()>();
        let t = std::thread::spawn(move || {
            hold(holder.slot()).unwrap();
            held_tx.send(()).unwrap();
            let _ = go_rx.recv();
            // Returns: the thread ends, and the kernel marks its word.
        });
        held_rx.recv().unwrap();
        assert_eq!(bell.watch_life(Duration::from_millis(5)), Life::Held);
        go_tx.send(()).unwrap();
        let mut seen = Life::Held;
        for _ in 0..20 {
            seen = bell.watch_life(Duration::from_secs(1));
            if seen == Life::Ended {
                break;
            }
        }
        assert_eq!(seen, Life::Ended);
        t.join().unwrap();
        drop(other);
        bell.reset_life();
        assert_eq!(bell.watch_life(Duration::from_millis(5)), Life::Unheld);
    }

    /// The child process of `a_killed_process_is_seen_by_its_watcher`: holds
    /// the word of the doorbell `TL_LIFE_BELL` names until killed.
    #[test]
    #[ignore = "run by a_killed_process_is_seen_by_its_watcher, as its child"]
    fn hold_for_parent() {
        let path = std::env::var_os("TL_LIFE_BELL").expect("run as a child, with TL_LIFE_BELL");
        let bell = Doorbell::open(std::path::Path::new(&path)).unwrap();
        bell.hold_life().unwrap();
        let seen = bell.seq();
        loop {
            let _ = bell.wait(seen, Duration::from_secs(60));
        }
    }

    /// Guards what the orchestrator relies on: a member process killed by
    /// SIGKILL is seen ended through its life word (and then exits as usual).
    #[test]
    fn a_killed_process_is_seen_by_its_watcher() {
        let path = bell_path("killed");
        let bell = Doorbell::create(&path).unwrap();
        let mut child = std::process::Command::new(std::env::current_exe().unwrap())
            .args(["--exact", "doorbell::tests::hold_for_parent", "--ignored", "--nocapture", "--test-threads=1"])
            .env("TL_LIFE_BELL", &path)
            .stdout(std::process::Stdio::null())
            .spawn()
            .unwrap();
        let mut seen = Life::Unheld;
        for _ in 0..100 {
            seen = bell.watch_life(Duration::from_millis(100));
            if seen != Life::Unheld {
                break;
            }
        }
        std::fs::remove_file(&path).unwrap();
        assert_eq!(seen, Life::Held, "the child holds the word");
        child.kill().unwrap();
        for _ in 0..20 {
            seen = bell.watch_life(Duration::from_secs(1));
            if seen == Life::Ended {
                break;
            }
        }
        assert_eq!(seen, Life::Ended);
        let status = child.wait().unwrap();
        assert!(!status.success(), "{status}");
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
