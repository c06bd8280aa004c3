//! Where control requests come from (DESIGN.md §4): the run's iceoryx2
//! request-response service, for `twinlayer ctl` in other processes, or a
//! channel, for a caller in the same process (tests of live operation). The
//! clock serves either between steps and never knows which.

use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender, TryRecvError};
use std::time::Duration;

use twinlayer_control::ControlServer;
use twinlayer_wire::control::codec::{decode_command, encode_reply};
use twinlayer_wire::control::{Command, Refusal, Reply};
use twinlayer_wire::transport::CallError;

/// A source of control requests.
pub trait ControlPort {
    /// Answers every request waiting, each with `handle`; returns how many.
    fn serve(&mut self, handle: &mut dyn FnMut(Command) -> Reply) -> Result<usize, CallError>;
}

/// The run's control service over iceoryx2: requests decoded, replies
/// encoded (the codec is [`twinlayer_wire::control::codec`]'s). A message that
/// does not decode gets a [`Refusal::Malformed`] reply and changes nothing.
pub struct IpcControl {
    server: ControlServer,
}

impl IpcControl {
    /// Serves `server`.
    pub fn new(server: ControlServer) -> Self {
        Self { server }
    }
}

impl ControlPort for IpcControl {
    fn serve(&mut self, handle: &mut dyn FnMut(Command) -> Reply) -> Result<usize, CallError> {
        self.server.poll(&mut |bytes: &[u8]| {
            let reply = match decode_command(bytes) {
                Ok(c) => handle(c),
                Err(e) => {
                    tracing::warn!("refused a control message: {e}");
                    Err(Refusal::Malformed(e.to_string()))
                }
            };
            encode_reply(&reply)
        })
    }
}

type Request = (Command, Sender<Reply>);

/// Control requests over a channel, from a [`ControlHandle`] in this process.
pub struct ChannelControl {
    requests: Receiver<Request>,
}

/// The caller's end of a [`ChannelControl`]; clone it for several callers.
#[derive(Clone)]
pub struct ControlHandle {
    requests: Sender<Request>,
}

/// A control channel: the clock's end and the caller's.
pub fn channel() -> (ChannelControl, ControlHandle) {
    let (tx, rx) = mpsc::channel();
    (ChannelControl { requests: rx }, ControlHandle { requests: tx })
}

impl ControlPort for ChannelControl {
    fn serve(&mut self, handle: &mut dyn FnMut(Command) -> Reply) -> Result<usize, CallError> {
        let mut served = 0;
        loop {
            match self.requests.try_recv() {
                Ok((command, reply)) => {
                    // A caller that gave up is no reason to stop serving.
                    let _ = reply.send(handle(command));
                    served += 1;
                }
                Err(TryRecvError::Empty | TryRecvError::Disconnected) => return Ok(served),
            }
        }
    }
}

impl ControlHandle {
    /// Sends `command` and waits up to `timeout` for its reply:
    /// [`CallError::NotRunning`] when the run has ended,
    /// [`CallError::Timeout`] when no boundary came in time.
    pub fn call(&self, command: Command, timeout: Duration) -> Result<Reply, CallError> {
        let (tx, rx) = mpsc::channel();
        self.requests.send((command, tx)).map_err(|_| CallError::NotRunning)?;
        match rx.recv_timeout(timeout) {
            Ok(reply) => Ok(reply),
            Err(RecvTimeoutError::Timeout) => Err(CallError::Timeout(timeout)),
            Err(RecvTimeoutError::Disconnected) => Err(CallError::NotRunning),
        }
    }
}
