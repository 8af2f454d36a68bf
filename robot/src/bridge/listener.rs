//! [`BridgeListener`]: binds an address and serves one [`Robot`] to one client at a time with
//! [`super::server`].
//!
//! A robot has one arm, so it has one driver: while a client is connected, another connection
//! is answered `busy: another client is connected` and closed, never queued (a queued client
//! would take the arm over the moment the first one lets go, from a state it has not seen).
//! Whatever ends a connection (the client leaving, a wrong token, a malformed, oversized or
//! out-of-order request, a silent client), the listener goes on accepting others.
//!
//! The accept loop runs on a thread of its own, so it can turn clients away while the robot is
//! being served on the caller's thread (the robot itself need not be `Send`). Turning a client
//! away happens on a short-lived thread per refusal, a few at most, so a flood of connections
//! cannot stall the accept loop or pile up threads.

use std::net::TcpStream;
use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, Shutdown as NetShutdown, SocketAddr, TcpListener};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread;
use std::time::Duration;

use super::server::{
    LINGER, ServeConfig, ServeEnd, close_gracefully, error_line, send, serve_session,
};
use super::session::{SessionRobot, SharedRobot};
use crate::robot::Robot;

/// The port `zm-robot bridge-serve` listens on and `zm-robot run --bridge` connects to by
/// default.
pub const DEFAULT_PORT: u16 = 7070;

/// The reply to a connection made while another client holds the arm.
pub const BUSY_MESSAGE: &str = "busy: another client is connected";

/// Refusals in flight at once; connections beyond are dropped without a word.
const MAX_REFUSALS: usize = 8;

/// How long the accept loop waits after a failed accept (out of file descriptors, say) before
/// trying again, so such a failure does not spin a core.
const ACCEPT_BACKOFF: Duration = Duration::from_millis(50);

#[derive(Debug, thiserror::Error)]
pub enum ListenError {
    #[error("the bridge token is empty: every client, loopback included, must authenticate")]
    EmptyToken,
    #[error("cannot listen on {address}: {source}")]
    Bind {
        address: SocketAddr,
        #[source]
        source: std::io::Error,
    },
}

/// What happened on the listener, for the caller's log.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ListenEvent {
    /// A client's connection ended; the robot was stopped unless the end is `Refused`.
    Served { peer: SocketAddr, end: ServeEnd },
    /// A client was turned away because another one is connected.
    Busy { peer: SocketAddr },
    /// Accepting a connection failed; the listener goes on.
    AcceptFailed(String),
}

/// Ends a [`BridgeListener::serve`] from any thread: the accept loop stops, and the connected
/// client, if any, is disconnected (which stops the robot).
#[derive(Debug, Clone)]
pub struct ShutdownHandle {
    inner: Arc<ShutdownState>,
}

#[derive(Debug)]
struct ShutdownState {
    requested: AtomicBool,
    /// Where a connection wakes an accept blocked in the kernel.
    wake: SocketAddr,
    /// The connected client's stream, to disconnect it.
    current: Mutex<Option<TcpStream>>,
}

impl ShutdownHandle {
    /// Asks the listener to stop. Returns at once; `serve` returns once the connected client's
    /// session has wound down.
    pub fn shutdown(&self) {
        self.inner.requested.store(true, Ordering::SeqCst);
        if let Some(stream) = self.current().take() {
            let _ = stream.shutdown(NetShutdown::Both);
        }
        // A blocking accept only returns on a connection: make one.
        let _ = TcpStream::connect_timeout(&self.inner.wake, Duration::from_secs(1));
    }

    pub fn is_requested(&self) -> bool {
        self.inner.requested.load(Ordering::SeqCst)
    }

    fn current(&self) -> MutexGuard<'_, Option<TcpStream>> {
        // A poisoned lock only means a panic elsewhere; the slot itself is still sound.
        self.inner
            .current
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }
}

/// Shuts the listener down when the serving loop exits, however it exits, so the accept
/// thread never outlives it.
struct ShutdownOnDrop<'a>(&'a ShutdownHandle);

impl Drop for ShutdownOnDrop<'_> {
    fn drop(&mut self) {
        self.0.shutdown();
    }
}

/// What the accept thread hands the serving loop.
enum Incoming {
    Client(TcpStream, SocketAddr),
    Busy(SocketAddr),
    AcceptFailed(String),
}

/// A bound bridge address that serves one robot to one client at a time.
#[derive(Debug)]
pub struct BridgeListener {
    listener: TcpListener,
    address: SocketAddr,
    config: ServeConfig,
    shutdown: ShutdownHandle,
}

impl BridgeListener {
    /// Binds `address` (port 0 picks a free port; see [`local_addr`](Self::local_addr)).
    /// Refuses an empty token: there is no unauthenticated mode, on loopback either.
    pub fn bind(address: SocketAddr, config: ServeConfig) -> Result<BridgeListener, ListenError> {
        if config.token.is_empty() {
            return Err(ListenError::EmptyToken);
        }
        let bind_error = |source| ListenError::Bind { address, source };
        let listener = TcpListener::bind(address).map_err(bind_error)?;
        let local = listener.local_addr().map_err(bind_error)?;
        let wake_ip = match local.ip() {
            IpAddr::V4(ip) if ip.is_unspecified() => IpAddr::V4(Ipv4Addr::LOCALHOST),
            IpAddr::V6(ip) if ip.is_unspecified() => IpAddr::V6(Ipv6Addr::LOCALHOST),
            ip => ip,
        };
        Ok(BridgeListener {
            listener,
            address: local,
            config,
            shutdown: ShutdownHandle {
                inner: Arc::new(ShutdownState {
                    requested: AtomicBool::new(false),
                    wake: SocketAddr::new(wake_ip, local.port()),
                    current: Mutex::new(None),
                }),
            },
        })
    }

    /// The address actually bound.
    pub fn local_addr(&self) -> SocketAddr {
        self.address
    }

    /// A handle that ends [`serve`](Self::serve) from another thread.
    pub fn shutdown_handle(&self) -> ShutdownHandle {
        self.shutdown.clone()
    }

    /// Serves `robot` to one client at a time until [`ShutdownHandle::shutdown`], reporting
    /// each connection's end (and each client turned away) to `on_event`, on this thread: a
    /// client turned away during a session is reported once that session has ended. Every
    /// session drives the same robot, so a stop that latches stays for later clients (see
    /// [`SharedRobot`]).
    pub fn serve(self, robot: &mut dyn Robot, on_event: impl FnMut(&ListenEvent)) {
        self.serve_sessions(&mut SharedRobot(robot), on_event);
    }

    /// [`serve`](Self::serve), each authenticated session driving the robot `robots` hands it
    /// ([`FreshEachSession`](super::session::FreshEachSession) restores a simulator for each).
    pub fn serve_sessions(
        self,
        robots: &mut dyn SessionRobot,
        mut on_event: impl FnMut(&ListenEvent),
    ) {
        let BridgeListener {
            listener,
            config,
            shutdown,
            ..
        } = self;
        // Set from the moment a client is handed over until its session has stopped the robot.
        let busy = AtomicBool::new(false);
        let (tx, rx) = mpsc::channel();
        thread::scope(|scope| {
            let _stop_accepting = ShutdownOnDrop(&shutdown);
            scope.spawn(|| accept_loop(&listener, &shutdown, &busy, tx));
            for incoming in rx {
                let event = match incoming {
                    Incoming::Client(stream, peer) => {
                        *shutdown.current() = stream.try_clone().ok();
                        // Checked after the stream is in place: a shutdown that came first is
                        // seen here, one that comes later finds the stream and disconnects it.
                        if shutdown.is_requested() {
                            break;
                        }
                        let end = serve_session(&stream, robots, &config, || {
                            shutdown.current().take();
                            busy.store(false, Ordering::SeqCst);
                        });
                        ListenEvent::Served { peer, end }
                    }
                    Incoming::Busy(peer) => ListenEvent::Busy { peer },
                    Incoming::AcceptFailed(e) => ListenEvent::AcceptFailed(e),
                };
                on_event(&event);
            }
        });
    }
}

/// Accepts until shutdown; hands a client over when none is connected, turns it away otherwise.
fn accept_loop(
    listener: &TcpListener,
    shutdown: &ShutdownHandle,
    busy: &AtomicBool,
    tx: mpsc::Sender<Incoming>,
) {
    let refusals = Arc::new(AtomicUsize::new(0));
    loop {
        let accepted = listener.accept();
        if shutdown.is_requested() {
            return;
        }
        let sent = match accepted {
            Ok((stream, peer)) => {
                if busy.swap(true, Ordering::SeqCst) {
                    refuse_busy(stream, &refusals);
                    tx.send(Incoming::Busy(peer))
                } else {
                    tx.send(Incoming::Client(stream, peer))
                }
            }
            Err(e) => {
                thread::sleep(ACCEPT_BACKOFF);
                tx.send(Incoming::AcceptFailed(e.to_string()))
            }
        };
        if sent.is_err() {
            return;
        }
    }
}

/// Tells a client the arm is taken and closes its connection, on a thread of its own so a
/// client that neither reads nor closes cannot hold up the accept loop.
fn refuse_busy(stream: TcpStream, in_flight: &Arc<AtomicUsize>) {
    if in_flight.fetch_add(1, Ordering::SeqCst) >= MAX_REFUSALS {
        in_flight.fetch_sub(1, Ordering::SeqCst);
        return;
    }
    let counter = Arc::clone(in_flight);
    let spawned = thread::Builder::new()
        .name("bridge-busy".into())
        .spawn(move || {
            let _ = stream.set_write_timeout(Some(LINGER));
            let _ = send(&stream, &error_line(BUSY_MESSAGE.into()));
            close_gracefully(&stream, LINGER);
            counter.fetch_sub(1, Ordering::SeqCst);
        });
    if spawned.is_err() {
        in_flight.fetch_sub(1, Ordering::SeqCst);
    }
}
