//! The control plane's transport: bytes in, bytes out.
//!
//! A run has one control service, `twinlayer/control`, an iceoryx2
//! request-response service of `[u8]` requests and `[u8]` replies under the
//! run's prefix. The orchestrator creates it and serves it
//! ([`ControlServer`]), polling between steps; a `twinlayer ctl` process opens
//! it ([`ControlClient`]) and makes one call at a time. What the bytes mean is
//! the codec's business, not this module's: the transport is dumb on purpose.
//!
//! Neither side ever blocks on the other: requests and replies overflow
//! safely, the server discards a reply it cannot deliver, and a client polls
//! for its reply with short sleeps up to a timeout. A request whose client
//! gave up before the server took it is never handed to the handler.
//!
//! # Limits
//!
//! - The ports are iceoryx2 `ipc` ports: neither end is `Send`; create and
//!   use each on one thread.
//! - Messages up to [`INITIAL_LEN`] use preallocated memory; longer ones, up
//!   to [`MAX_LEN`], make the sending port grow its segment (sparse shared
//!   memory: a 1 MiB reply grew the server's to 48 chunks of 2 MiB, hence the
//!   256 KiB limit).
//! - A killed server (`kill -9` of the orchestrator) still looks connected
//!   until its dead node is cleaned ([`twinlayer_ipc::RunBus::clean_dead_nodes`]):
//!   calls time out until then and give [`CallError::NotRunning`] after. A
//!   killed client keeps one of the [`MAX_CLIENTS`] slots until the same
//!   clean-up.
//! - While any client holds the service, it outlives its server: a new
//!   server for the same run fails to create it until the client lets go.

use std::time::{Duration, Instant};

use iceoryx2::active_request::ActiveRequest;
use iceoryx2::node::Node;
use iceoryx2::port::client::Client;
use iceoryx2::port::server::Server;
use iceoryx2::prelude::{AllocationStrategy, BackpressureStrategy, ServiceName, ipc};
use iceoryx2::service::builder::request_response::{RequestResponseCreateError, RequestResponseOpenError};
use iceoryx2::service::port_factory::client::ClientCreateError;
use iceoryx2::service::port_factory::request_response;

use twinlayer_wire::transport::{CallError, cause};

/// The control service's name, under the run's prefix.
pub const SERVICE: &str = "twinlayer/control";

/// Clients attached at once (`twinlayer ctl` processes, one client each; a
/// `ctl` that finds them all taken waits a moment for one to go).
pub const MAX_CLIENTS: usize = 32;

/// The request and reply size every port preallocates, in bytes. A longer
/// message makes its port allocate a larger segment (the next power of two)
/// and keep it.
pub const INITIAL_LEN: usize = 4 * 1024;

/// The longest request or reply, in bytes.
pub const MAX_LEN: usize = 256 * 1024;

/// How long a client sleeps between looks for its reply.
const POLL_INTERVAL: Duration = Duration::from_millis(1);

/// Requests a client may have outstanding: `call` makes one at a time.
const ACTIVE_REQUESTS: usize = 1;

type ControlService = request_response::PortFactory<ipc::Service, [u8], (), [u8], ()>;

fn service_name() -> Result<ServiceName, CallError> {
    ServiceName::new(SERVICE).map_err(|e| CallError::Service { what: "service name", source: cause(e) })
}

/// The orchestrator's end: creates the run's control service and answers
/// its requests.
pub struct ControlServer {
    server: Server<ipc::Service, [u8], (), [u8], ()>,
    _service: ControlService,
}

impl ControlServer {
    /// Creates the control service of `node`'s run and its one server.
    pub fn create(node: &Node<ipc::Service>) -> Result<Self, CallError> {
        let service = node
            .service_builder(&service_name()?)
            .request_response::<[u8], [u8]>()
            .max_servers(1)
            .max_clients(MAX_CLIENTS)
            .max_nodes(MAX_CLIENTS + 1)
            .max_active_requests_per_client(ACTIVE_REQUESTS)
            .max_loaned_requests(1)
            .max_response_buffer_size(1)
            .max_borrowed_responses_per_pending_response(1)
            .enable_safe_overflow_for_requests(true)
            .enable_safe_overflow_for_responses(true)
            // A request whose client timed out and left is dropped, not
            // executed behind its back.
            .enable_fire_and_forget_requests(false)
            .create()
            .map_err(|e| match e {
                RequestResponseCreateError::AlreadyExists => CallError::AlreadyServed,
                e => CallError::Service { what: "service", source: cause(e) },
            })?;
        let server = service
            .server_builder()
            .initial_max_slice_len(INITIAL_LEN)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .max_loaned_responses_per_request(1)
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|e| CallError::Service { what: "server", source: cause(e) })?;
        Ok(Self { server, _service: service })
    }

    /// Answers every pending request with what `handle` returns for it,
    /// without waiting for any; returns how many requests were handled.
    ///
    /// A reply longer than [`MAX_LEN`], or one that cannot be allocated, is
    /// logged and replaced by an empty reply; one that cannot be delivered
    /// (its client left) is logged and dropped. Only failing to receive is an
    /// error.
    pub fn poll(&self, handle: &mut dyn FnMut(&[u8]) -> Vec<u8>) -> Result<usize, CallError> {
        let mut handled = 0;
        while let Some(request) =
            self.server.receive().map_err(|e| CallError::Service { what: "receive", source: cause(e) })?
        {
            let reply = handle(request.payload());
            handled += 1;
            if let Err(e) = answer(&request, &reply) {
                tracing::warn!(len = reply.len(), "control reply not delivered: {e}");
            }
        }
        Ok(handled)
    }
}

/// Sends `reply` to `request`'s client, or an empty reply when `reply` is
/// too long or its memory cannot be had.
fn answer(request: &ActiveRequest<ipc::Service, [u8], (), [u8], ()>, reply: &[u8]) -> Result<(), CallError> {
    let fail = |source| CallError::Service { what: "reply", source };
    let loaned = if reply.len() > MAX_LEN {
        Err(CallError::TooLarge { len: reply.len(), max: MAX_LEN })
    } else {
        request.loan_slice_uninit(reply.len()).map_err(|e| fail(cause(e)))
    };
    let response = match loaned {
        Ok(response) => response.write_from_slice(reply),
        Err(why) => {
            tracing::warn!(len = reply.len(), "control reply not sent ({why}): sending an empty reply");
            request.loan_slice_uninit(0).map_err(|e| fail(cause(e)))?.write_from_slice(&[])
        }
    };
    response.send().map_err(|e| fail(cause(e)))
}

/// A process's end for talking to a running run's orchestrator.
pub struct ControlClient {
    client: Client<ipc::Service, [u8], (), [u8], ()>,
    _service: ControlService,
}

impl ControlClient {
    /// Opens the control service of `node`'s run; [`CallError::NotRunning`]
    /// when the run has none.
    pub fn open(node: &Node<ipc::Service>) -> Result<Self, CallError> {
        let service =
            node.service_builder(&service_name()?).request_response::<[u8], [u8]>().open().map_err(|e| match e {
                RequestResponseOpenError::DoesNotExist | RequestResponseOpenError::IsMarkedForDestruction => {
                    CallError::NotRunning
                }
                RequestResponseOpenError::ExceedsMaxNumberOfNodes => CallError::TooManyClients(MAX_CLIENTS),
                e => CallError::Service { what: "service", source: cause(e) },
            })?;
        let client = service
            .client_builder()
            .initial_max_slice_len(INITIAL_LEN)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .max_active_requests(ACTIVE_REQUESTS)
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|e| match e {
                ClientCreateError::ExceedsMaxSupportedClients => CallError::TooManyClients(MAX_CLIENTS),
                e => CallError::Service { what: "client", source: cause(e) },
            })?;
        Ok(Self { client, _service: service })
    }

    /// Sends `request` and waits up to `timeout` for its reply.
    ///
    /// [`CallError::Timeout`] when no reply came in time (the server is busy,
    /// hangs, or its process was killed), [`CallError::NotRunning`] when no
    /// server took the request or the server went away without replying.
    pub fn call(&self, request: &[u8], timeout: Duration) -> Result<Vec<u8>, CallError> {
        if request.len() > MAX_LEN {
            return Err(CallError::TooLarge { len: request.len(), max: MAX_LEN });
        }
        let fail = |what, source| CallError::Service { what, source };
        let pending = self
            .client
            .loan_slice_uninit(request.len())
            .map_err(|e| fail("request", cause(e)))?
            .write_from_slice(request)
            .send()
            .map_err(|e| fail("request", cause(e)))?;
        if pending.number_of_server_connections() == 0 {
            return Err(CallError::NotRunning);
        }
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(reply) = pending.receive().map_err(|e| fail("reply", cause(e)))? {
                return Ok(reply.payload().to_vec());
            }
            // The server dropped the request or went away; a reply sent just
            // before that is in the buffer already.
            if !pending.is_connected() {
                return match pending.receive().map_err(|e| fail("reply", cause(e)))? {
                    Some(reply) => Ok(reply.payload().to_vec()),
                    None => Err(CallError::NotRunning),
                };
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(CallError::Timeout(timeout));
            }
            std::thread::sleep(POLL_INTERVAL.min(deadline - now));
        }
    }
}

#[cfg(test)]
mod tests {
    use std::sync::mpsc;
    use std::thread::JoinHandle;

    use super::*;
    use twinlayer_ipc::RunBus;
    use twinlayer_wire::msg::Member;

    const LONG: Duration = Duration::from_secs(10);

    /// A run of its own per test; its files are removed on drop, also when
    /// the test fails.
    struct Run {
        bus: RunBus,
    }

    impl Run {
        fn new(test: &str) -> Self {
            Self { bus: RunBus::new(&format!("control-{test}-{}", std::process::id())).unwrap() }
        }

        fn client_node(&self) -> Node<ipc::Service> {
            self.bus.named_node(&format!("ctl-{}", std::process::id())).unwrap()
        }

        /// Asserts that every port and node of the run, dropped by now, took
        /// its shared memory with it, and that removing the run's files
        /// leaves nothing. (Only iceoryx2's node counter, the per-prefix
        /// `node.<version>.global_mgmt` segment, outlives its nodes on
        /// purpose: `RunBus::remove_files` takes it.)
        fn assert_clean(&self) {
            let held: Vec<_> =
                self.bus.shm_files().into_iter().filter(|f| !f.to_string_lossy().ends_with(".global_mgmt")).collect();
            assert_eq!(held, Vec::<std::path::PathBuf>::new(), "shared memory still held");
            self.bus.remove_files();
            assert_eq!(self.bus.shm_files(), Vec::<std::path::PathBuf>::new());
            assert!(!self.bus.root().exists());
        }
    }

    impl Drop for Run {
        fn drop(&mut self) {
            self.bus.remove_files();
        }
    }

    type Handler = Box<dyn FnMut(&[u8]) -> Vec<u8> + Send>;

    /// A server on a thread of its own, polling until its client's test is
    /// done; joining it gives how many requests it handled.
    struct Served {
        stop: mpsc::Sender<()>,
        thread: JoinHandle<usize>,
    }

    impl Served {
        fn start(bus: &RunBus, mut handle: Handler) -> Self {
            let bus = bus.clone();
            let (ready_tx, ready) = mpsc::channel();
            let (stop, stopped) = mpsc::channel();
            let thread = std::thread::spawn(move || {
                let node = bus.node(Member::ORCHESTRATOR).unwrap();
                let server = ControlServer::create(&node).unwrap();
                ready_tx.send(()).unwrap();
                let mut handled = 0;
                while stopped.try_recv().is_err() {
                    handled += server.poll(&mut handle).unwrap();
                    std::thread::sleep(Duration::from_micros(200));
                }
                handled
            });
            ready.recv().unwrap();
            Self { stop, thread }
        }

        fn join(self) -> usize {
            self.stop.send(()).unwrap();
            self.thread.join().unwrap()
        }
    }

    #[test]
    fn echo_round_trip() {
        // Guards the basic path: what a client sends reaches the handler as
        // sent, and the handler's bytes come back as returned (empty ones too).
        let run = Run::new("echo");
        let served = Served::start(&run.bus, Box::new(|r: &[u8]| r.to_vec()));
        {
            let node = run.client_node();
            let client = ControlClient::open(&node).unwrap();
            assert_eq!(client.call(b"status", LONG).unwrap(), b"status");
            assert_eq!(client.call(&[0, 255, 1], LONG).unwrap(), [0, 255, 1]);
            assert_eq!(client.call(b"", LONG).unwrap(), b"");
        }
        assert_eq!(served.join(), 3);
        run.assert_clean();
    }

    #[test]
    fn requests_are_answered_in_order() {
        // Guards the pairing of requests and replies: each call gets the reply
        // to its own request, in the order they were sent, from two clients.
        let run = Run::new("order");
        let mut seen = 0u8;
        let served = Served::start(
            &run.bus,
            Box::new(move |r: &[u8]| {
                seen += 1;
                [&[seen], r].concat()
            }),
        );
        {
            let (node_a, node_b) = (run.client_node(), run.client_node());
            let a = ControlClient::open(&node_a).unwrap();
            let b = ControlClient::open(&node_b).unwrap();
            for i in 0..20u8 {
                let client = if i % 3 == 0 { &b } else { &a };
                assert_eq!(client.call(&[i, i], LONG).unwrap(), [i + 1, i, i]);
            }
        }
        assert_eq!(served.join(), 20);
        run.assert_clean();
    }

    #[test]
    fn a_server_that_does_not_poll_times_out() {
        // Guards the timeout: a call to a server that does not poll returns
        // Timeout after its timeout instead of waiting for ever, the abandoned
        // request is not handed to the handler later, and the client works on.
        let run = Run::new("timeout");
        let bus = run.bus.clone();
        let (ready_tx, ready) = mpsc::channel();
        let (poll_tx, poll) = mpsc::channel::<()>();
        let (first_tx, first) = mpsc::channel();
        // Creates a server, polls once when told to, then on until told to
        // stop.
        let server = std::thread::spawn(move || {
            let node = bus.node(Member::ORCHESTRATOR).unwrap();
            let server = ControlServer::create(&node).unwrap();
            ready_tx.send(()).unwrap();
            poll.recv().unwrap();
            first_tx.send(server.poll(&mut |r| r.to_vec()).unwrap()).unwrap();
            let mut later = 0;
            while !matches!(poll.try_recv(), Err(mpsc::TryRecvError::Disconnected)) {
                later += server.poll(&mut |r| r.to_vec()).unwrap();
                std::thread::sleep(Duration::from_micros(200));
            }
            later
        });
        ready.recv().unwrap();
        {
            let node = run.client_node();
            let client = ControlClient::open(&node).unwrap();
            let timeout = Duration::from_millis(50);
            let start = Instant::now();
            assert!(matches!(client.call(b"ping", timeout), Err(CallError::Timeout(t)) if t == timeout));
            assert!(start.elapsed() >= timeout);
            poll_tx.send(()).unwrap();
            assert_eq!(first.recv().unwrap(), 0, "the abandoned request was handled");
            assert_eq!(client.call(b"again", LONG).unwrap(), b"again");
        }
        drop(poll_tx);
        assert_eq!(server.join().unwrap(), 1);
        run.assert_clean();
    }

    #[test]
    fn no_service_is_not_running() {
        // Guards the message a user sees for a run that is not running: opening
        // a client without a control service gives NotRunning.
        let run = Run::new("absent");
        {
            let node = run.client_node();
            assert!(matches!(ControlClient::open(&node), Err(CallError::NotRunning)));
        }
        run.assert_clean();
    }

    #[test]
    fn a_server_that_leaves_is_not_running() {
        // Guards against waiting out the timeout when the orchestrator exits:
        // a call after the server is gone, and a call whose server goes while
        // it waits, both give NotRunning.
        let run = Run::new("leaves");
        {
            let node = run.client_node();
            let client = {
                let server_node = run.bus.node(Member::ORCHESTRATOR).unwrap();
                let _server = ControlServer::create(&server_node).unwrap();
                ControlClient::open(&node).unwrap()
            };
            assert!(matches!(client.call(b"ping", LONG), Err(CallError::NotRunning)));
        }
        {
            let bus = run.bus.clone();
            let (ready_tx, ready) = mpsc::channel();
            // Creates a server, waits for a request and drops the server
            // without taking it.
            let server = std::thread::spawn(move || {
                let node = bus.node(Member::ORCHESTRATOR).unwrap();
                let server = ControlServer::create(&node).unwrap();
                ready_tx.send(()).unwrap();
                while !server.server.has_requests().unwrap() {
                    std::thread::sleep(Duration::from_millis(1));
                }
            });
            ready.recv().unwrap();
            let node = run.client_node();
            let client = ControlClient::open(&node).unwrap();
            assert!(matches!(client.call(b"ping", LONG), Err(CallError::NotRunning)));
            server.join().unwrap();
        }
        run.assert_clean();
    }

    #[test]
    fn long_requests_and_replies() {
        // Guards messages longer than what the ports preallocate: a 10 KiB
        // request and reply, and a reply of the longest length, arrive whole.
        let run = Run::new("long");
        let served = Served::start(
            &run.bus,
            Box::new(|r: &[u8]| match r {
                b"big" => (0..MAX_LEN as u32).map(|i| (i % 251) as u8).collect(),
                r => r.iter().rev().copied().collect(),
            }),
        );
        {
            let node = run.client_node();
            let client = ControlClient::open(&node).unwrap();
            let request: Vec<u8> = (0..10 * 1024).map(|i: u32| (i % 253) as u8).collect();
            let reply = client.call(&request, LONG).unwrap();
            assert_eq!(reply, request.iter().rev().copied().collect::<Vec<u8>>());
            let big = client.call(b"big", LONG).unwrap();
            assert_eq!(big.len(), MAX_LEN);
            assert!(big.iter().enumerate().all(|(i, &b)| b == (i % 251) as u8));
        }
        assert_eq!(served.join(), 2);
        run.assert_clean();
    }

    #[test]
    fn too_long_messages() {
        // Guards the size limit: a request over MAX_LEN is refused before it is
        // sent, a reply over it arrives empty, and the client works on after.
        let run = Run::new("too-long");
        let served =
            Served::start(&run.bus, Box::new(|r: &[u8]| if r == b"huge" { vec![7; MAX_LEN + 1] } else { r.to_vec() }));
        {
            let node = run.client_node();
            let client = ControlClient::open(&node).unwrap();
            let huge = vec![0; MAX_LEN + 1];
            assert!(matches!(
                client.call(&huge, LONG),
                Err(CallError::TooLarge { len, max }) if len == MAX_LEN + 1 && max == MAX_LEN
            ));
            assert_eq!(client.call(b"huge", LONG).unwrap(), b"");
            assert_eq!(client.call(b"small", LONG).unwrap(), b"small");
        }
        assert_eq!(served.join(), 2);
        run.assert_clean();
    }
    /// The test binary's child in `a_killed_server_times_out`: serves the
    /// run named by this variable until it is killed.
    const CHILD_SERVER: &str = "TWINLAYER_CONTROL_TEST_SERVER";

    /// A child process, killed on drop.
    struct Child(std::process::Child);

    impl Drop for Child {
        fn drop(&mut self) {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }

    #[test]
    fn a_killed_server_times_out() {
        // Guards what ctl sees when the orchestrator is killed (`kill -9`): a
        // call waiting for a reply, and calls after, time out rather than
        // hang (the dead server still looks connected), and once the dead
        // node is cleaned a call gives NotRunning.
        if let Ok(id) = std::env::var(CHILD_SERVER) {
            // The child: serves, hangs on "hang", and exits on its own if
            // nobody kills it.
            let started = Instant::now();
            let bus = RunBus::new(&id).unwrap();
            let node = bus.node(Member::ORCHESTRATOR).unwrap();
            let server = ControlServer::create(&node).unwrap();
            while started.elapsed() < Duration::from_secs(30) {
                server
                    .poll(&mut |r| {
                        if r == b"hang" {
                            std::thread::sleep(Duration::from_secs(30));
                        }
                        r.to_vec()
                    })
                    .unwrap();
                std::thread::sleep(Duration::from_millis(1));
            }
            std::process::exit(1);
        }
        let run = Run::new("killed");
        let child = Child(
            std::process::Command::new(std::env::current_exe().unwrap())
                .args(["--exact", "tests::a_killed_server_times_out", "--nocapture"])
                .env(CHILD_SERVER, run.bus.run_id())
                .stdout(std::process::Stdio::null())
                .spawn()
                .unwrap(),
        );
        {
            let node = run.client_node();
            let started = Instant::now();
            // The child creates the service before its server port: until
            // both exist, opening or calling says NotRunning.
            let client = loop {
                let reply = ControlClient::open(&node).and_then(|c| c.call(b"hi", LONG).map(|r| (c, r)));
                match reply {
                    Err(CallError::NotRunning) if started.elapsed() < LONG => {
                        std::thread::sleep(Duration::from_millis(5))
                    }
                    reply => {
                        let (client, reply) = reply.unwrap();
                        assert_eq!(reply, b"hi");
                        break client;
                    }
                }
            };
            let pid = child.0.id().to_string();
            let killer = std::thread::spawn(move || {
                std::thread::sleep(Duration::from_millis(50));
                assert!(std::process::Command::new("kill").arg("-KILL").arg(pid).status().unwrap().success());
            });
            let short = Duration::from_millis(300);
            assert!(matches!(client.call(b"hang", short), Err(CallError::Timeout(_))));
            killer.join().unwrap();
            drop(child);
            assert!(matches!(client.call(b"hi", short), Err(CallError::Timeout(_))));
            assert!(run.bus.clean_dead_nodes() >= 1);
            assert!(matches!(client.call(b"hi", LONG), Err(CallError::NotRunning)));
        }
        run.assert_clean();
    }
}
