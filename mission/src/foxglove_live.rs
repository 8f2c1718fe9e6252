//! Serving a run live to Foxglove (`--live`): the Foxglove WebSocket protocol, version 1
//! (subprotocol `foxglove.websocket.v1`, <https://github.com/foxglove/ws-protocol>), on a
//! loopback TCP address while `map` or `search` runs.
//!
//! The channels are the recording's ([`crate::mcap_recording`]): the same topics, JSON messages
//! described by the same JSON schemas, so Foxglove draws a live run as it draws its MCAP file.
//! What the server does of the protocol:
//!
//! - on connection: `serverInfo` (capability `time`), then one `advertise` of every channel;
//! - `subscribe` / `unsubscribe` from the client; a subscription to an unknown channel or with an
//!   id already in use is refused with a `status` warning, as the protocol asks;
//! - binary *Message Data* (opcode 1: subscription id, receive time in ns, payload) for every
//!   message of a subscribed channel, and binary *Time* (opcode 2) with the run's clock, so
//!   Foxglove's timeline follows simulated or log time, not the wall clock;
//! - a channel whose messages are state rather than stream (the map, landmarks, aisles, plan,
//!   deliberation state, the final paths) is *latched*: a client that subscribes late is sent its
//!   last message at once, so a viewer connecting mid-run sees the map without waiting for the
//!   next one.
//!
//! The run must never wait for a viewer. Publishing takes a lock, copies the message into each
//! subscribed client's bounded queue ([`CLIENT_QUEUE`] messages) and returns; each client has its
//! own thread that writes its queue to its socket. A client too slow to keep up loses the
//! messages that do not fit ([`CLIENT_QUEUE`] messages or [`CLIENT_QUEUE_BYTES`], counted in
//! [`LiveSummary::dropped`]), never the run's time; a
//! client whose socket blocks for [`WRITE_TIMEOUT`] is disconnected. The server listens only on
//! a loopback address: the protocol has no authentication.
//!
//! The protocol's types and encodings are here in every build; the server (threads, sockets,
//! the WebSocket handshake by `tungstenite`) only with the `live` cargo feature.

use serde::{Deserialize, Serialize};
use std::net::SocketAddr;
use std::time::Duration;

/// The WebSocket subprotocol the server speaks.
pub const SUBPROTOCOL: &str = "foxglove.websocket.v1";
/// Where `--live` serves when given no address: Foxglove's default for this protocol.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";
/// Messages queued per client before the newest are dropped for it.
pub const CLIENT_QUEUE: usize = 4096;
/// Payload bytes queued per client before the newest are dropped for it (a map is a few
/// hundred kilobytes: this bounds a stalled client's memory, not the count above).
pub const CLIENT_QUEUE_BYTES: usize = 64 << 20;
/// At most this many clients at once; more are refused at connection.
pub const MAX_CLIENTS: usize = 16;
/// A client whose socket accepts nothing for this long is disconnected.
pub const WRITE_TIMEOUT: Duration = Duration::from_secs(1);
/// Opcode of a binary *Message Data* frame (server to client).
pub const OP_MESSAGE_DATA: u8 = 0x01;
/// Opcode of a binary *Time* frame (server to client).
pub const OP_TIME: u8 = 0x02;

/// Where and how to serve (`--live [ADDR]`, `--live-wait SECS`).
#[derive(Clone, Debug, PartialEq)]
pub struct LiveOptions {
    /// The loopback address to listen on (port 0: any free port).
    pub addr: SocketAddr,
    /// Before the run starts, wait up to this long for a client to subscribe (0: do not wait).
    pub wait_s: f64,
}

impl LiveOptions {
    /// Parses `--live`'s address; refuses one that is not loopback.
    ///
    /// # Errors
    /// [`LiveError::Address`] naming the text and why.
    pub fn parse(addr: &str, wait_s: f64) -> Result<LiveOptions, LiveError> {
        let bad = |reason: String| LiveError::Address {
            addr: addr.to_owned(),
            reason,
        };
        let parsed: SocketAddr = addr
            .parse()
            .map_err(|e| bad(format!("not an IP address and port ({e})")))?;
        if !parsed.ip().is_loopback() {
            return Err(bad(
                "not a loopback address: the Foxglove protocol has no authentication, so the server listens only on this machine (127.0.0.1 or ::1)".into(),
            ));
        }
        if !(wait_s.is_finite() && wait_s >= 0.0) {
            return Err(bad(format!("--live-wait {wait_s}: must be ≥ 0 s")));
        }
        Ok(LiveOptions {
            addr: parsed,
            wait_s,
        })
    }
}

/// The server could not be started.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// The address is not one the server may listen on.
    #[error("--live {addr}: {reason}")]
    Address {
        /// As given.
        addr: String,
        /// Why not.
        reason: String,
    },
    /// Listening failed (the port is taken, say).
    #[error("--live {addr}: cannot listen: {source}")]
    Bind {
        /// The address.
        addr: SocketAddr,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// A client could not connect (see [`connect`]).
    #[error("cannot connect to ws://{addr}: {reason}")]
    Connect {
        /// The address.
        addr: String,
        /// Why.
        reason: String,
    },
    /// This build has no server.
    #[error("--live: this build has no Foxglove server (build with `--features live`)")]
    NotBuilt,
}

/// What a live server did, when it stopped.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct LiveSummary {
    /// Where it listened.
    pub addr: String,
    /// Clients that completed the handshake.
    pub clients: u64,
    /// Connections refused (no `foxglove.websocket.v1` offered, a failed handshake, too many
    /// clients).
    pub refused: u64,
    /// Messages the run published (on all channels, subscribed or not).
    pub published: u64,
    /// Message Data frames written to clients (one per subscribed client per message).
    pub sent: u64,
    /// Messages lost to a client's full queue.
    pub dropped: u64,
}

impl std::fmt::Display for LiveSummary {
    /// `served ws://ADDR: …`, as the commands print it.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "served ws://{} (Foxglove): {} client(s), {} messages published, {} sent, {} dropped",
            self.addr, self.clients, self.published, self.sent, self.dropped
        )
    }
}

/// One advertised channel, as the `advertise` operation lists it.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct ChannelInfo {
    /// The server's id for it (from 1).
    pub id: u32,
    /// Its topic.
    pub topic: String,
    /// Its messages' encoding (`json`).
    pub encoding: String,
    /// Its schema's name (`foxglove.LaserScan`, …).
    pub schema_name: String,
    /// Its schema, as text.
    pub schema: String,
    /// The schema's encoding (`jsonschema`).
    pub schema_encoding: String,
}

/// A server-to-client JSON operation.
#[derive(Debug, Serialize)]
#[serde(tag = "op", rename_all = "camelCase")]
pub enum ServerOp<'a> {
    /// Sent first on every connection.
    #[serde(rename_all = "camelCase")]
    ServerInfo {
        /// The server's name.
        name: &'a str,
        /// Optional features it has.
        capabilities: &'a [&'a str],
        /// Free-form metadata.
        metadata: std::collections::BTreeMap<&'a str, String>,
        /// Tells a reconnecting client whether this is the same server instance.
        session_id: String,
    },
    /// Channels that exist.
    Advertise {
        /// Them.
        channels: &'a [ChannelInfo],
    },
    /// A message for the user (0 info, 1 warning, 2 error).
    Status {
        /// Its level.
        level: u8,
        /// Its text.
        message: String,
    },
}

/// One subscription of a `subscribe` operation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct Subscription {
    /// The client's id for it.
    pub id: u32,
    /// The channel.
    pub channel_id: u32,
}

/// A client-to-server JSON operation (the ones this server acts on; any other is ignored, as
/// the capabilities it declares allow no other).
#[derive(Debug, PartialEq, Eq, Deserialize)]
#[serde(tag = "op", rename_all = "camelCase")]
pub enum ClientOp {
    /// Start streaming channels.
    Subscribe {
        /// Which, under which ids.
        subscriptions: Vec<Subscription>,
    },
    /// Stop.
    #[serde(rename_all = "camelCase")]
    Unsubscribe {
        /// The subscriptions' ids.
        subscription_ids: Vec<u32>,
    },
    /// Anything else.
    #[serde(other)]
    Other,
}

/// A *Message Data* frame: opcode 1, subscription id (u32 LE), receive time (u64 LE, ns),
/// payload.
#[must_use]
pub fn message_data_frame(subscription: u32, log_ns: u64, payload: &[u8]) -> Vec<u8> {
    let mut frame = Vec::with_capacity(13 + payload.len());
    frame.push(OP_MESSAGE_DATA);
    frame.extend_from_slice(&subscription.to_le_bytes());
    frame.extend_from_slice(&log_ns.to_le_bytes());
    frame.extend_from_slice(payload);
    frame
}

/// A *Time* frame: opcode 2, time (u64 LE, ns).
#[must_use]
pub fn time_frame(ns: u64) -> [u8; 9] {
    let mut frame = [0u8; 9];
    frame[0] = OP_TIME;
    frame[1..].copy_from_slice(&ns.to_le_bytes());
    frame
}

/// A binary server frame, decoded (for clients: the tests, and a user's own tools).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ServerFrame<'a> {
    /// Message Data.
    Message {
        /// The subscription it is for.
        subscription: u32,
        /// Its receive time (ns).
        log_ns: u64,
        /// Its payload.
        payload: &'a [u8],
    },
    /// Time.
    Time(u64),
}

/// Decodes a binary server frame; `None` for an unknown opcode or a short frame.
#[must_use]
pub fn decode_server_frame(frame: &[u8]) -> Option<ServerFrame<'_>> {
    let (&op, rest) = frame.split_first()?;
    match op {
        OP_MESSAGE_DATA => {
            let subscription = u32::from_le_bytes(rest.get(..4)?.try_into().ok()?);
            let log_ns = u64::from_le_bytes(rest.get(4..12)?.try_into().ok()?);
            Some(ServerFrame::Message {
                subscription,
                log_ns,
                payload: rest.get(12..)?,
            })
        }
        OP_TIME => Some(ServerFrame::Time(u64::from_le_bytes(
            rest.get(..8)?.try_into().ok()?,
        ))),
        _ => None,
    }
}

#[cfg(feature = "live")]
pub use server::{LiveServer, connect};
/// The WebSocket library the server speaks through, for clients of it (the tests) to use the
/// same version.
#[cfg(feature = "live")]
pub use tungstenite;

/// Without the `live` feature: no server can exist (the type has no values), so
/// [`LiveServer::bind`] is the only way in and it refuses.
#[cfg(not(feature = "live"))]
#[derive(Debug)]
pub enum LiveServer {}

#[cfg(not(feature = "live"))]
impl LiveServer {
    /// Always [`LiveError::NotBuilt`].
    ///
    /// # Errors
    /// Always.
    pub fn bind(_options: &LiveOptions) -> Result<LiveServer, LiveError> {
        Err(LiveError::NotBuilt)
    }

    /// Unreachable: there is no server.
    #[must_use]
    pub fn local_addr(&self) -> SocketAddr {
        match *self {}
    }

    /// Unreachable: there is no server.
    pub fn advertise(&self, _topic: &str, _schema_name: &str, _schema: &str) -> u32 {
        match *self {}
    }

    /// Unreachable: there is no server.
    pub fn advertise_all(&self, _channels: &[(&str, &str, &str)]) -> Vec<u32> {
        match *self {}
    }

    /// Unreachable: there is no server.
    pub fn publish(&self, _channel: u32, _log_ns: u64, _payload: &[u8], _latch: bool) {
        match *self {}
    }

    /// Unreachable: there is no server.
    pub fn time(&self, _ns: u64) {
        match *self {}
    }

    /// Unreachable: there is no server.
    #[must_use]
    pub fn wait_for_subscriber(&self, _timeout: Duration) -> bool {
        match *self {}
    }

    /// Unreachable: there is no server.
    #[must_use]
    pub fn shutdown(self) -> LiveSummary {
        match self {}
    }
}

#[cfg(feature = "live")]
mod server {
    use super::{
        CLIENT_QUEUE, CLIENT_QUEUE_BYTES, ChannelInfo, ClientOp, LiveError, LiveOptions,
        LiveSummary, MAX_CLIENTS, SUBPROTOCOL, ServerOp, WRITE_TIMEOUT, message_data_frame,
        time_frame,
    };
    use std::collections::{BTreeMap, HashMap};
    use std::io::ErrorKind;
    use std::net::{SocketAddr, TcpListener, TcpStream};
    use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
    use std::sync::mpsc::{Receiver, SyncSender, TryRecvError, TrySendError, sync_channel};
    use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
    use std::thread::JoinHandle;
    use std::time::{Duration, Instant};
    use tungstenite::handshake::server::{ErrorResponse, Request, Response};
    use tungstenite::http::{HeaderValue, StatusCode};
    use tungstenite::{Bytes, Message, WebSocket};

    /// How long a client thread waits for the client's next message before writing its queue,
    /// and the accept loop between polls.
    const POLL: Duration = Duration::from_millis(5);
    /// A client has this long to complete the HTTP upgrade.
    const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(5);

    /// What a client thread is handed to write.
    enum Outgoing {
        /// Message Data for subscription `subscription`.
        Data {
            subscription: u32,
            log_ns: u64,
            payload: Bytes,
        },
        /// A Time frame.
        Time(u64),
        /// A JSON operation, encoded.
        Text(String),
    }

    struct Client {
        id: u64,
        tx: SyncSender<Outgoing>,
        /// Payload bytes in `tx`'s queue (added when queued, taken off when written).
        queued_bytes: Arc<AtomicUsize>,
        /// channel id → the client's subscription id.
        subscriptions: HashMap<u32, u32>,
    }

    #[derive(Default)]
    struct State {
        channels: Vec<ChannelInfo>,
        /// Latched channels' last message (receive time, payload).
        latched: HashMap<u32, (u64, Bytes)>,
        clients: Vec<Client>,
        next_client: u64,
        time_ns: Option<u64>,
        stopping: bool,
    }

    #[derive(Default)]
    struct Counters {
        clients: AtomicU64,
        refused: AtomicU64,
        published: AtomicU64,
        sent: AtomicU64,
        dropped: AtomicU64,
    }

    struct Shared {
        state: Mutex<State>,
        /// Signalled when a client subscribes.
        subscribed: Condvar,
        counters: Counters,
        session: String,
    }

    impl Shared {
        fn lock(&self) -> MutexGuard<'_, State> {
            // A client thread that panicked leaves the state as consistent as before its
            // call: every change is one push, insert or retain.
            self.state.lock().unwrap_or_else(PoisonError::into_inner)
        }
    }

    /// A running Foxglove WebSocket server (see the [module docs](super)). Dropping it stops
    /// it as [`LiveServer::shutdown`] does.
    pub struct LiveServer {
        addr: SocketAddr,
        shared: Arc<Shared>,
        stop: Arc<AtomicBool>,
        accept: Option<JoinHandle<Vec<JoinHandle<()>>>>,
    }

    impl std::fmt::Debug for LiveServer {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.debug_struct("LiveServer")
                .field("addr", &self.addr)
                .finish_non_exhaustive()
        }
    }

    impl LiveServer {
        /// Listens on `options.addr` and starts accepting clients.
        ///
        /// # Errors
        /// [`LiveError::Bind`] when the address cannot be listened on.
        pub fn bind(options: &LiveOptions) -> Result<LiveServer, LiveError> {
            let bind_err = |source| LiveError::Bind {
                addr: options.addr,
                source,
            };
            let listener = TcpListener::bind(options.addr).map_err(bind_err)?;
            listener.set_nonblocking(true).map_err(bind_err)?;
            let addr = listener.local_addr().map_err(bind_err)?;
            let session = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_millis().to_string())
                .unwrap_or_default();
            let shared = Arc::new(Shared {
                state: Mutex::new(State::default()),
                subscribed: Condvar::new(),
                counters: Counters::default(),
                session,
            });
            let stop = Arc::new(AtomicBool::new(false));
            let accept = {
                let (shared, stop) = (Arc::clone(&shared), Arc::clone(&stop));
                std::thread::Builder::new()
                    .name("foxglove-accept".into())
                    .spawn(move || accept_loop(&listener, &shared, &stop))
                    .map_err(bind_err)?
            };
            Ok(LiveServer {
                addr,
                shared,
                stop,
                accept: Some(accept),
            })
        }

        /// The address it listens on (with the port chosen when 0 was asked).
        #[must_use]
        pub fn local_addr(&self) -> SocketAddr {
            self.addr
        }

        /// Adds a channel (JSON messages, a JSON schema) and advertises it to every client.
        /// Returns its id.
        pub fn advertise(&self, topic: &str, schema_name: &str, schema: &str) -> u32 {
            self.advertise_all(&[(topic, schema_name, schema)])
                .first()
                .copied()
                .unwrap_or(0)
        }

        /// Adds channels `(topic, schema name, JSON schema)` and advertises them to every
        /// client in one `advertise`, so a client sees them all at once (and subscribes to
        /// them in one go). Returns their ids, in order.
        pub fn advertise_all(&self, channels: &[(&str, &str, &str)]) -> Vec<u32> {
            let mut state = self.shared.lock();
            let first = state.channels.len();
            for (topic, schema_name, schema) in channels {
                let id = u32::try_from(state.channels.len())
                    .unwrap_or(u32::MAX - 1)
                    .saturating_add(1);
                state.channels.push(ChannelInfo {
                    id,
                    topic: (*topic).to_owned(),
                    encoding: "json".into(),
                    schema_name: (*schema_name).to_owned(),
                    schema: (*schema).to_owned(),
                    schema_encoding: "jsonschema".into(),
                });
            }
            let added = state.channels.get(first..).unwrap_or_default();
            let text =
                serde_json::to_string(&ServerOp::Advertise { channels: added }).unwrap_or_default();
            let ids = added.iter().map(|c| c.id).collect();
            for c in &state.clients {
                // A full queue loses this advertisement for that client only; it was too slow
                // to keep up anyway.
                let _ = c.tx.try_send(Outgoing::Text(text.clone()));
            }
            ids
        }

        /// Publishes one message on `channel` to every client subscribed to it; `latch` keeps
        /// it for clients that subscribe later. Never blocks on a client.
        pub fn publish(&self, channel: u32, log_ns: u64, payload: &[u8], latch: bool) {
            let counters = &self.shared.counters;
            counters.published.fetch_add(1, Ordering::Relaxed);
            let mut state = self.shared.lock();
            let subscribed = state
                .clients
                .iter()
                .any(|c| c.subscriptions.contains_key(&channel));
            if !subscribed && !latch {
                return;
            }
            let payload = Bytes::copy_from_slice(payload);
            if latch {
                state.latched.insert(channel, (log_ns, payload.clone()));
            }
            for c in &state.clients {
                if let Some(&subscription) = c.subscriptions.get(&channel) {
                    enqueue(c, subscription, log_ns, &payload, counters);
                }
            }
        }

        /// Tells every client the run's time (ns): Foxglove's clock follows it.
        pub fn time(&self, ns: u64) {
            let mut state = self.shared.lock();
            state.time_ns = Some(ns);
            for c in &state.clients {
                let _ = c.tx.try_send(Outgoing::Time(ns));
            }
        }

        /// Waits until some client has subscribed to a channel, at most `timeout`. True when
        /// one has.
        #[must_use]
        pub fn wait_for_subscriber(&self, timeout: Duration) -> bool {
            let deadline = Instant::now() + timeout;
            let mut state = self.shared.lock();
            loop {
                if state.clients.iter().any(|c| !c.subscriptions.is_empty()) {
                    return true;
                }
                let now = Instant::now();
                if now >= deadline {
                    return false;
                }
                state = self
                    .shared
                    .subscribed
                    .wait_timeout(state, deadline - now)
                    .unwrap_or_else(PoisonError::into_inner)
                    .0;
            }
        }

        /// Stops: every client is sent what is queued for it and a close frame, then every
        /// thread is joined.
        #[must_use]
        pub fn shutdown(mut self) -> LiveSummary {
            self.stop_and_join();
            let c = &self.shared.counters;
            LiveSummary {
                addr: self.addr.to_string(),
                clients: c.clients.load(Ordering::Relaxed),
                refused: c.refused.load(Ordering::Relaxed),
                published: c.published.load(Ordering::Relaxed),
                sent: c.sent.load(Ordering::Relaxed),
                dropped: c.dropped.load(Ordering::Relaxed),
            }
        }

        fn stop_and_join(&mut self) {
            {
                let mut state = self.shared.lock();
                state.stopping = true;
                // Dropping the senders lets each client thread drain its queue and close.
                state.clients.clear();
            }
            self.stop.store(true, Ordering::Relaxed);
            if let Some(accept) = self.accept.take() {
                for client in accept.join().unwrap_or_default() {
                    let _ = client.join();
                }
            }
        }
    }

    impl Drop for LiveServer {
        fn drop(&mut self) {
            self.stop_and_join();
        }
    }

    /// Queues Message Data for client `c`, or counts it dropped when its queue is full.
    fn enqueue(c: &Client, subscription: u32, log_ns: u64, payload: &Bytes, counters: &Counters) {
        let len = payload.len();
        if c.queued_bytes.load(Ordering::Relaxed).saturating_add(len) > CLIENT_QUEUE_BYTES {
            counters.dropped.fetch_add(1, Ordering::Relaxed);
            return;
        }
        c.queued_bytes.fetch_add(len, Ordering::Relaxed);
        let item = Outgoing::Data {
            subscription,
            log_ns,
            payload: payload.clone(),
        };
        if let Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) = c.tx.try_send(item) {
            c.queued_bytes.fetch_sub(len, Ordering::Relaxed);
            counters.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Accepts connections until `stop`; returns the client threads.
    fn accept_loop(
        listener: &TcpListener,
        shared: &Arc<Shared>,
        stop: &AtomicBool,
    ) -> Vec<JoinHandle<()>> {
        let mut threads: Vec<JoinHandle<()>> = Vec::new();
        while !stop.load(Ordering::Relaxed) {
            match listener.accept() {
                Ok((stream, _)) => {
                    threads.retain(|t| !t.is_finished());
                    if threads.len() >= MAX_CLIENTS {
                        shared.counters.refused.fetch_add(1, Ordering::Relaxed);
                        continue;
                    }
                    let shared = Arc::clone(shared);
                    let spawned = std::thread::Builder::new()
                        .name("foxglove-client".into())
                        .spawn(move || serve_client(stream, &shared));
                    match spawned {
                        Ok(t) => threads.push(t),
                        Err(_) => {
                            // The connection is dropped with the closure.
                        }
                    }
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => std::thread::sleep(POLL),
                // A connection reset before it was accepted, or descriptors exhausted: try
                // again after a pause.
                Err(_) => std::thread::sleep(POLL),
            }
        }
        threads
    }

    /// The handshake's answer: the protocol selected, or 400 when the client does not offer
    /// it.
    #[allow(clippy::result_large_err)] // tungstenite's callback signature.
    fn select_subprotocol(
        request: &Request,
        mut response: Response,
    ) -> Result<Response, ErrorResponse> {
        let offered = request
            .headers()
            .get_all("Sec-WebSocket-Protocol")
            .iter()
            .filter_map(|v| v.to_str().ok())
            .flat_map(|v| v.split(','))
            .any(|p| p.trim() == SUBPROTOCOL);
        if !offered {
            let mut refusal = ErrorResponse::new(Some(format!(
                "this server speaks only the {SUBPROTOCOL} subprotocol"
            )));
            *refusal.status_mut() = StatusCode::BAD_REQUEST;
            return Err(refusal);
        }
        response.headers_mut().insert(
            "Sec-WebSocket-Protocol",
            HeaderValue::from_static(SUBPROTOCOL),
        );
        Ok(response)
    }

    fn serve_client(stream: TcpStream, shared: &Shared) {
        let ready = stream
            .set_nonblocking(false)
            .and_then(|()| stream.set_read_timeout(Some(HANDSHAKE_TIMEOUT)))
            .and_then(|()| stream.set_write_timeout(Some(WRITE_TIMEOUT)))
            .and_then(|()| stream.set_nodelay(true));
        let ws = match ready {
            Ok(()) => tungstenite::accept_hdr(stream, select_subprotocol).ok(),
            Err(_) => None,
        };
        let Some(mut ws) = ws.filter(|ws| ws.get_ref().set_read_timeout(Some(POLL)).is_ok()) else {
            shared.counters.refused.fetch_add(1, Ordering::Relaxed);
            return;
        };
        shared.counters.clients.fetch_add(1, Ordering::Relaxed);
        let (tx, rx) = sync_channel(CLIENT_QUEUE);
        let queued_bytes = Arc::new(AtomicUsize::new(0));
        let (id, hello) = {
            let mut state = shared.lock();
            if state.stopping {
                return;
            }
            let id = state.next_client;
            state.next_client = id.saturating_add(1);
            state.clients.push(Client {
                id,
                tx,
                queued_bytes: Arc::clone(&queued_bytes),
                subscriptions: HashMap::new(),
            });
            let mut hello = vec![
                Message::text(
                    serde_json::to_string(&ServerOp::ServerInfo {
                        name: "contextslam",
                        capabilities: &["time"],
                        metadata: BTreeMap::from([("version", env!("CARGO_PKG_VERSION").into())]),
                        session_id: shared.session.clone(),
                    })
                    .unwrap_or_default(),
                ),
                Message::text(
                    serde_json::to_string(&ServerOp::Advertise {
                        channels: &state.channels,
                    })
                    .unwrap_or_default(),
                ),
            ];
            if let Some(ns) = state.time_ns {
                hello.push(Message::binary(time_frame(ns).to_vec()));
            }
            (id, hello)
        };
        // A socket that failed (or timed out) is not written again: closing it would wait
        // out the write timeout once more.
        if !matches!(
            client_loop(&mut ws, id, hello, &rx, &queued_bytes, shared),
            Err(Ended::Failed)
        ) {
            let _ = ws.close(None);
            let _ = ws.flush();
        }
        shared.lock().clients.retain(|c| c.id != id);
    }

    /// Why a client's connection ended.
    enum Ended {
        Closed,
        Failed,
    }

    fn client_loop(
        ws: &mut WebSocket<TcpStream>,
        id: u64,
        hello: Vec<Message>,
        rx: &Receiver<Outgoing>,
        queued_bytes: &AtomicUsize,
        shared: &Shared,
    ) -> Result<(), Ended> {
        for m in hello {
            ws.write(m).map_err(|_| Ended::Failed)?;
        }
        ws.flush().map_err(|_| Ended::Failed)?;
        loop {
            match ws.read() {
                Ok(Message::Text(text)) => client_text(text.as_str(), id, shared),
                Ok(Message::Close(_)) => return Err(Ended::Closed),
                Ok(_) => {}
                Err(tungstenite::Error::Io(e))
                    if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {}
                Err(_) => return Err(Ended::Failed),
            }
            let mut wrote = false;
            loop {
                let item = match rx.try_recv() {
                    Ok(item) => item,
                    Err(TryRecvError::Empty) => break,
                    // The server stops: what was queued is written; close.
                    Err(TryRecvError::Disconnected) => {
                        ws.flush().map_err(|_| Ended::Failed)?;
                        return Ok(());
                    }
                };
                let message = match item {
                    Outgoing::Data {
                        subscription,
                        log_ns,
                        payload,
                    } => {
                        shared.counters.sent.fetch_add(1, Ordering::Relaxed);
                        queued_bytes.fetch_sub(payload.len(), Ordering::Relaxed);
                        Message::binary(message_data_frame(subscription, log_ns, &payload))
                    }
                    Outgoing::Time(ns) => Message::binary(time_frame(ns).to_vec()),
                    Outgoing::Text(text) => Message::text(text),
                };
                ws.write(message).map_err(|_| Ended::Failed)?;
                wrote = true;
            }
            if wrote {
                ws.flush().map_err(|_| Ended::Failed)?;
            }
        }
    }

    /// A client's JSON operation.
    fn client_text(text: &str, id: u64, shared: &Shared) {
        let op: ClientOp = match serde_json::from_str(text) {
            Ok(op) => op,
            Err(e) => {
                status(shared, id, format!("cannot read the client's message: {e}"));
                return;
            }
        };
        let mut state = shared.lock();
        let State {
            channels,
            latched,
            clients,
            ..
        } = &mut *state;
        let Some(client) = clients.iter_mut().find(|c| c.id == id) else {
            return;
        };
        match op {
            ClientOp::Subscribe { subscriptions } => {
                let mut refused = Vec::new();
                for s in subscriptions {
                    let known = channels.iter().any(|c| c.id == s.channel_id);
                    let id_in_use = client.subscriptions.values().any(|&v| v == s.id);
                    if !known || id_in_use || client.subscriptions.contains_key(&s.channel_id) {
                        refused.push(s);
                        continue;
                    }
                    client.subscriptions.insert(s.channel_id, s.id);
                    if let Some((log_ns, payload)) = latched.get(&s.channel_id) {
                        // Queued under the lock, so it goes before any newer message.
                        enqueue(client, s.id, *log_ns, payload, &shared.counters);
                    }
                }
                if !refused.is_empty() {
                    let text = serde_json::to_string(&ServerOp::Status {
                        level: 1,
                        message: format!(
                            "subscriptions refused (unknown channel, or an id or channel already subscribed): {refused:?}"
                        ),
                    })
                    .unwrap_or_default();
                    let _ = client.tx.try_send(Outgoing::Text(text));
                }
                shared.subscribed.notify_all();
            }
            ClientOp::Unsubscribe { subscription_ids } => {
                client
                    .subscriptions
                    .retain(|_, sub| !subscription_ids.contains(sub));
            }
            ClientOp::Other => {}
        }
    }

    /// Connects to the Foxglove WebSocket server at `addr` as a client, offering
    /// [`SUBPROTOCOL`] and checking the server selected it; retries the TCP connection for up
    /// to `retry_for` while the server starts. For the tests and the headless client example.
    ///
    /// # Errors
    /// [`LiveError::Connect`] naming the address and why.
    pub fn connect(addr: &str, retry_for: Duration) -> Result<WebSocket<TcpStream>, LiveError> {
        use tungstenite::client::IntoClientRequest;
        let fail = |reason: String| LiveError::Connect {
            addr: addr.to_owned(),
            reason,
        };
        let deadline = Instant::now() + retry_for;
        let stream = loop {
            match TcpStream::connect(addr) {
                Ok(s) => break s,
                Err(_) if Instant::now() < deadline => std::thread::sleep(POLL * 4),
                Err(e) => return Err(fail(e.to_string())),
            }
        };
        let mut request = format!("ws://{addr}/")
            .into_client_request()
            .map_err(|e| fail(e.to_string()))?;
        request.headers_mut().insert(
            "Sec-WebSocket-Protocol",
            HeaderValue::from_static(SUBPROTOCOL),
        );
        let (ws, response) =
            tungstenite::client(request, stream).map_err(|e| fail(format!("handshake: {e}")))?;
        let selected = response
            .headers()
            .get("Sec-WebSocket-Protocol")
            .and_then(|v| v.to_str().ok());
        if selected != Some(SUBPROTOCOL) {
            return Err(fail(format!(
                "the server selected subprotocol {selected:?}, not {SUBPROTOCOL}"
            )));
        }
        Ok(ws)
    }

    fn status(shared: &Shared, id: u64, message: String) {
        let text =
            serde_json::to_string(&ServerOp::Status { level: 1, message }).unwrap_or_default();
        if let Some(c) = shared.lock().clients.iter().find(|c| c.id == id) {
            let _ = c.tx.try_send(Outgoing::Text(text));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_round_trip_and_short_frames_are_refused() {
        let frame = message_data_frame(7, 1_234_567_890_123, b"{\"a\":1}");
        assert_eq!(frame[0], OP_MESSAGE_DATA);
        assert_eq!(&frame[1..5], &7u32.to_le_bytes());
        assert_eq!(
            decode_server_frame(&frame),
            Some(ServerFrame::Message {
                subscription: 7,
                log_ns: 1_234_567_890_123,
                payload: b"{\"a\":1}",
            })
        );
        assert_eq!(
            decode_server_frame(&time_frame(42)),
            Some(ServerFrame::Time(42))
        );
        for cut in 0..13 {
            assert_eq!(decode_server_frame(&frame[..cut]), None, "{cut} bytes");
        }
        assert_eq!(decode_server_frame(&[9, 0, 0]), None);
    }

    #[test]
    fn client_operations_parse_as_the_protocol_writes_them() {
        let sub: ClientOp = serde_json::from_str(
            r#"{"op":"subscribe","subscriptions":[{"id":0,"channelId":3},{"id":1,"channelId":5}]}"#,
        )
        .unwrap();
        assert_eq!(
            sub,
            ClientOp::Subscribe {
                subscriptions: vec![
                    Subscription {
                        id: 0,
                        channel_id: 3
                    },
                    Subscription {
                        id: 1,
                        channel_id: 5
                    }
                ]
            }
        );
        let unsub: ClientOp =
            serde_json::from_str(r#"{"op":"unsubscribe","subscriptionIds":[0,1]}"#).unwrap();
        assert_eq!(
            unsub,
            ClientOp::Unsubscribe {
                subscription_ids: vec![0, 1]
            }
        );
        let other: ClientOp =
            serde_json::from_str(r#"{"op":"getParameters","parameterNames":[]}"#).unwrap();
        assert_eq!(other, ClientOp::Other);
    }

    #[test]
    fn server_operations_serialise_with_the_protocols_field_names() {
        let info = serde_json::to_value(ServerOp::ServerInfo {
            name: "x",
            capabilities: &["time"],
            metadata: Default::default(),
            session_id: "1".into(),
        })
        .unwrap();
        assert_eq!(info["op"], "serverInfo");
        assert_eq!(info["sessionId"], "1");
        assert_eq!(info["capabilities"][0], "time");
        let channel = ChannelInfo {
            id: 1,
            topic: "/scan".into(),
            encoding: "json".into(),
            schema_name: "foxglove.LaserScan".into(),
            schema: "{}".into(),
            schema_encoding: "jsonschema".into(),
        };
        let ad = serde_json::to_value(ServerOp::Advertise {
            channels: std::slice::from_ref(&channel),
        })
        .unwrap();
        assert_eq!(ad["op"], "advertise");
        assert_eq!(ad["channels"][0]["schemaName"], "foxglove.LaserScan");
        assert_eq!(ad["channels"][0]["schemaEncoding"], "jsonschema");
    }

    #[test]
    fn only_loopback_addresses_are_served() {
        assert!(LiveOptions::parse("127.0.0.1:8765", 0.0).is_ok());
        assert!(LiveOptions::parse("[::1]:0", 1.0).is_ok());
        let e = LiveOptions::parse("0.0.0.0:8765", 0.0).unwrap_err();
        assert!(e.to_string().contains("loopback"), "{e}");
        let e = LiveOptions::parse("localhost", 0.0).unwrap_err();
        assert!(e.to_string().contains("--live localhost"), "{e}");
        assert!(LiveOptions::parse("127.0.0.1:1", -1.0).is_err());
    }
}

/// The server against a client on loopback TCP.
#[cfg(all(test, feature = "live"))]
mod server_tests {
    use super::*;
    use serde_json::{Value, json};
    use std::net::TcpStream;
    use tungstenite::client::IntoClientRequest;
    use tungstenite::{Message, WebSocket};

    fn serve() -> LiveServer {
        LiveServer::bind(&LiveOptions::parse("127.0.0.1:0", 0.0).unwrap()).unwrap()
    }

    fn connect(
        server: &LiveServer,
        protocol: Option<&str>,
    ) -> tungstenite::Result<WebSocket<TcpStream>> {
        let addr = server.local_addr();
        let stream = TcpStream::connect(addr).unwrap();
        stream
            .set_read_timeout(Some(Duration::from_secs(10)))
            .unwrap();
        let mut request = format!("ws://{addr}/").into_client_request().unwrap();
        if let Some(p) = protocol {
            request
                .headers_mut()
                .insert("Sec-WebSocket-Protocol", p.parse().unwrap());
        }
        tungstenite::client(request, stream)
            .map(|(ws, _)| ws)
            .map_err(|e| match e {
                tungstenite::HandshakeError::Failure(e) => e,
                tungstenite::HandshakeError::Interrupted(_) => panic!("blocking handshake"),
            })
    }

    fn text(ws: &mut WebSocket<TcpStream>) -> Value {
        match ws.read().unwrap() {
            Message::Text(t) => serde_json::from_str(t.as_str()).unwrap(),
            other => panic!("expected text, got {other:?}"),
        }
    }

    fn binary(ws: &mut WebSocket<TcpStream>) -> Vec<u8> {
        loop {
            match ws.read().unwrap() {
                Message::Binary(b) => return b.to_vec(),
                Message::Ping(_) | Message::Pong(_) => {}
                other => panic!("expected binary, got {other:?}"),
            }
        }
    }

    fn send(ws: &mut WebSocket<TcpStream>, value: Value) {
        ws.send(Message::text(value.to_string())).unwrap();
    }

    /// Waits until the server has registered `n` subscriptions in all (the client's subscribe
    /// is read by its thread asynchronously).
    fn settle(server: &LiveServer) {
        assert!(server.wait_for_subscriber(Duration::from_secs(10)));
        // The subscribe that woke the wait is in; what the client sent with it is too.
        std::thread::sleep(Duration::from_millis(50));
    }

    #[test]
    fn a_client_is_told_the_server_and_its_channels_then_streams_what_it_subscribed() {
        let server = serve();
        let scan = server.advertise("/scan", "foxglove.LaserScan", "{\"type\":\"object\"}");
        let mut ws = connect(&server, Some(SUBPROTOCOL)).unwrap();
        let info = text(&mut ws);
        assert_eq!(info["op"], "serverInfo");
        assert_eq!(info["capabilities"], json!(["time"]));
        let ad = text(&mut ws);
        assert_eq!(ad["op"], "advertise");
        assert_eq!(ad["channels"][0]["id"], scan);
        assert_eq!(ad["channels"][0]["topic"], "/scan");
        assert_eq!(ad["channels"][0]["encoding"], "json");
        // A channel added while connected is advertised to the client.
        let map = server.advertise("/map", "foxglove.Grid", "{}");
        let ad = text(&mut ws);
        assert_eq!(ad["channels"][0]["id"], map);
        assert_ne!(map, scan);

        // Nothing is streamed unsubscribed: this one is not sent (and not latched).
        server.publish(scan, 1, b"{\"n\":0}", false);
        send(
            &mut ws,
            json!({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": scan}]}),
        );
        settle(&server);
        server.publish(scan, 2_000, b"{\"n\":1}", false);
        server.publish(map, 3_000, b"{\"m\":1}", false);
        server.time(4_000);
        let frame = binary(&mut ws);
        assert_eq!(
            decode_server_frame(&frame),
            Some(ServerFrame::Message {
                subscription: 7,
                log_ns: 2_000,
                payload: b"{\"n\":1}"
            })
        );
        // The map's message is not for this client; the clock is.
        assert_eq!(
            decode_server_frame(&binary(&mut ws)),
            Some(ServerFrame::Time(4_000))
        );

        send(
            &mut ws,
            json!({"op": "unsubscribe", "subscriptionIds": [7]}),
        );
        std::thread::sleep(Duration::from_millis(50));
        server.publish(scan, 5_000, b"{\"n\":2}", false);
        server.time(6_000);
        assert_eq!(
            decode_server_frame(&binary(&mut ws)),
            Some(ServerFrame::Time(6_000))
        );

        let summary = server.shutdown();
        assert!(
            matches!(ws.read(), Ok(Message::Close(_))),
            "the server closes"
        );
        assert_eq!(summary.clients, 1);
        assert_eq!(summary.published, 4);
        assert_eq!(summary.sent, 1);
        assert_eq!(summary.dropped, 0);
    }

    #[test]
    fn a_late_subscriber_gets_the_last_latched_message_at_once() {
        let server = serve();
        let map = server.advertise("/map", "foxglove.Grid", "{}");
        server.publish(map, 1, b"{\"v\":1}", true);
        server.publish(map, 2, b"{\"v\":2}", true);
        let mut ws = connect(&server, Some(SUBPROTOCOL)).unwrap();
        let _ = (text(&mut ws), text(&mut ws));
        send(
            &mut ws,
            json!({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": map}]}),
        );
        assert_eq!(
            decode_server_frame(&binary(&mut ws)),
            Some(ServerFrame::Message {
                subscription: 1,
                log_ns: 2,
                payload: b"{\"v\":2}"
            })
        );
        drop(server);
    }

    #[test]
    fn bad_subscriptions_get_a_warning_and_a_client_without_the_subprotocol_is_refused() {
        let server = serve();
        let scan = server.advertise("/scan", "foxglove.LaserScan", "{}");
        assert!(connect(&server, None).is_err());
        assert!(connect(&server, Some("some.other.v1")).is_err());
        let mut ws = connect(&server, Some("x, foxglove.websocket.v1")).unwrap();
        let _ = (text(&mut ws), text(&mut ws));
        send(
            &mut ws,
            json!({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": 99}]}),
        );
        let status = text(&mut ws);
        assert_eq!(status["op"], "status");
        assert_eq!(status["level"], 1);
        send(
            &mut ws,
            json!({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": scan}]}),
        );
        send(
            &mut ws,
            json!({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": scan}]}),
        );
        assert_eq!(text(&mut ws)["op"], "status", "a channel subscribed twice");
        ws.send(Message::text("not json")).unwrap();
        assert_eq!(text(&mut ws)["op"], "status");
        let summary = server.shutdown();
        assert_eq!(summary.refused, 2);
        assert_eq!(summary.clients, 1);
    }

    #[test]
    fn a_client_that_does_not_read_loses_messages_never_the_publishers_time() {
        let server = serve();
        let scan = server.advertise("/scan", "foxglove.LaserScan", "{}");
        let mut ws = connect(&server, Some(SUBPROTOCOL)).unwrap();
        let _ = (text(&mut ws), text(&mut ws));
        send(
            &mut ws,
            json!({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": scan}]}),
        );
        settle(&server);
        // Far more than the queue and the socket's buffers hold, from a client that reads
        // nothing: publishing stays quick, and what does not fit is counted.
        let payload = vec![b'x'; 2 * CLIENT_QUEUE_BYTES / CLIENT_QUEUE];
        let t0 = std::time::Instant::now();
        let n = 2 * CLIENT_QUEUE as u64;
        for i in 0..n {
            server.publish(scan, i, &payload, false);
        }
        let publishing = t0.elapsed();
        assert!(publishing < Duration::from_secs(5), "{publishing:?}");
        let summary = server.shutdown();
        assert_eq!(summary.published, n);
        assert!(summary.dropped > 0, "{summary:?}");
        assert!(summary.dropped + summary.sent <= n, "{summary:?}");
        drop(ws);
    }

    #[test]
    fn a_taken_port_is_a_clear_error() {
        let server = serve();
        let taken = LiveOptions::parse(&server.local_addr().to_string(), 0.0).unwrap();
        let e = LiveServer::bind(&taken).unwrap_err();
        assert!(e.to_string().contains("cannot listen"), "{e}");
    }
}
