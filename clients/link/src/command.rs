//! The command service across the link, bridged over the link's Zenoh
//! session (the tunnel carries publish-subscribe and events only; the
//! command service is request-response).
//!
//! On the remote host the link is the command *server* of the local bus:
//! the CLI, the learner and the Python client talk to it as they would to
//! a daemon. Each request becomes a Zenoh query on [`COMMAND_KEY`]; on the
//! robot's host the link answers that query by sending the request to the
//! daemon as a local client, and the daemon's response goes back as the
//! reply. So a remote request passes every check a local one does.
//!
//! Two things change on the way, both on the robot's side:
//!
//! - `stamp_ns` (and the Cartesian target's) is translated from the
//!   sender's clock into the robot's by the heartbeats' conservative offset
//!   ([`crate::clock`]), so the daemon's own age bound (0.5 s) holds for
//!   remote requests too, counting the network: a translated stamp is
//!   never younger than the truth, and at most one heartbeat's one-way
//!   delay older. No estimate (no heartbeat round trip yet, or the sender
//!   lost): the request is refused with `LinkDown`; `Hold` and `EStop` are
//!   sent anyway (the daemon never refuses a stop for its age).
//! - `seq` is renumbered: the robot's link is one client of the daemon
//!   carrying many remote ones, and the daemon wants one increasing `seq`
//!   per client. The response carries the original back.
//!
//! A remote peer whose accepted motion may still be running, and whose
//! heartbeats stop, gets a `Hold` sent on its behalf: a lost link never
//! leaves the arm moving on stale intent; only an explicit `resume` moves
//! it again.

use iceoryx2::active_request::ActiveRequest;
use iceoryx2::pending_response::PendingResponse;
use iceoryx2::port::client::Client;
use iceoryx2::port::server::Server;
use iceoryx2::prelude::*;
use shm_schemas::{CartesianTarget, CommandKind, CommandRequest, CommandResponse, ErrorCode};
use zenoh::Wait;
use zenoh::handlers::FifoChannelHandler;
use zenoh::query::{Query, Queryable, Reply};

use crate::Bus;
use crate::clock::{Clocks, translate};

/// The Zenoh key of the command queries.
pub const COMMAND_KEY: &str = "apprentice/link/command";

const REQUEST_MAGIC: u32 = u32::from_le_bytes(*b"APRQ");
const RESPONSE_MAGIC: u32 = u32::from_le_bytes(*b"APRS");
const WIRE_VERSION: u16 = 1;

/// A request on the wire: 24 header bytes (magic, version, reserved, the
/// sending link's id) and the `CommandRequest` in its bus layout.
pub const REQUEST_BYTES: usize = 24 + core::mem::size_of::<CommandRequest>();
/// A response on the wire: 8 header bytes and the `CommandResponse`.
pub const RESPONSE_BYTES: usize = 8 + core::mem::size_of::<CommandResponse>();

/// Most requests in flight to the daemon (its per-client limit).
const MAX_IN_FLIGHT: usize = 4;

/// Little-endian writer.
struct Put(Vec<u8>);

impl Put {
    fn u16(&mut self, v: u16) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn u32(&mut self, v: u32) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn i32(&mut self, v: i32) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn u128(&mut self, v: u128) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn f64(&mut self, v: f64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
}

/// Little-endian reader over a slice whose length was checked.
struct Get<'a>(&'a [u8]);

impl Get<'_> {
    fn take<const N: usize>(&mut self) -> [u8; N] {
        let mut a = [0u8; N];
        a.copy_from_slice(&self.0[..N]);
        self.0 = &self.0[N..];
        a
    }
    fn u16(&mut self) -> u16 {
        u16::from_le_bytes(self.take())
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take())
    }
    fn i32(&mut self) -> i32 {
        i32::from_le_bytes(self.take())
    }
    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.take())
    }
    fn u128(&mut self) -> u128 {
        u128::from_le_bytes(self.take())
    }
    fn f64(&mut self) -> f64 {
        f64::from_le_bytes(self.take())
    }
}

fn header(b: &mut Get<'_>, magic: u32, what: &str) -> Result<(), String> {
    if b.u32() != magic {
        return Err(format!("not a {what} (magic)"));
    }
    let version = b.u16();
    if version != WIRE_VERSION {
        return Err(format!(
            "{what} version {version}, this link speaks {WIRE_VERSION}"
        ));
    }
    b.u16();
    Ok(())
}

/// A request from link `sender` on the wire.
pub fn encode_request(sender: u128, r: &CommandRequest) -> Vec<u8> {
    let mut p = Put(Vec::with_capacity(REQUEST_BYTES));
    p.u32(REQUEST_MAGIC);
    p.u16(WIRE_VERSION);
    p.u16(0);
    p.u128(sender);
    p.u64(r.stamp_ns);
    p.u64(r.seq);
    let t = &r.target;
    p.u64(t.stamp_ns);
    p.u64(t.seq);
    t.base_p_target_m.iter().for_each(|&v| p.f64(v));
    t.base_quat_target_xyzw.iter().for_each(|&v| p.f64(v));
    p.f64(t.max_speed_m_s);
    p.u32(t.flags);
    p.u32(t.reserved);
    r.q_target_rad.iter().for_each(|&v| p.f64(v));
    p.u32(r.joint_count);
    p.u32(r.kind);
    p.u64(r.path_id);
    p.0
}

/// The sender and the request of a wire request.
///
/// # Errors
/// What is wrong (length, magic, version).
pub fn decode_request(b: &[u8]) -> Result<(u128, CommandRequest), String> {
    if b.len() != REQUEST_BYTES {
        return Err(format!(
            "command request of {} bytes, expected {REQUEST_BYTES}",
            b.len()
        ));
    }
    let mut g = Get(b);
    header(&mut g, REQUEST_MAGIC, "command request")?;
    let sender = g.u128();
    let stamp_ns = g.u64();
    let seq = g.u64();
    let mut target = CartesianTarget {
        stamp_ns: g.u64(),
        seq: g.u64(),
        ..CartesianTarget::default()
    };
    target.base_p_target_m.iter_mut().for_each(|v| *v = g.f64());
    target
        .base_quat_target_xyzw
        .iter_mut()
        .for_each(|v| *v = g.f64());
    target.max_speed_m_s = g.f64();
    target.flags = g.u32();
    target.reserved = g.u32();
    let mut r = CommandRequest {
        stamp_ns,
        seq,
        target,
        ..CommandRequest::default()
    };
    r.q_target_rad.iter_mut().for_each(|v| *v = g.f64());
    r.joint_count = g.u32();
    r.kind = g.u32();
    r.path_id = g.u64();
    Ok((sender, r))
}

/// A response on the wire.
pub fn encode_response(r: &CommandResponse) -> Vec<u8> {
    let mut p = Put(Vec::with_capacity(RESPONSE_BYTES));
    p.u32(RESPONSE_MAGIC);
    p.u16(WIRE_VERSION);
    p.u16(0);
    p.u64(r.stamp_ns);
    p.u64(r.request_seq);
    p.u64(r.motion_id);
    p.f64(r.detail_value);
    p.i32(r.detail_index);
    p.u32(r.error);
    p.0
}

/// A wire response.
///
/// # Errors
/// What is wrong (length, magic, version).
pub fn decode_response(b: &[u8]) -> Result<CommandResponse, String> {
    if b.len() != RESPONSE_BYTES {
        return Err(format!(
            "command response of {} bytes, expected {RESPONSE_BYTES}",
            b.len()
        ));
    }
    let mut g = Get(b);
    header(&mut g, RESPONSE_MAGIC, "command response")?;
    Ok(CommandResponse {
        stamp_ns: g.u64(),
        request_seq: g.u64(),
        motion_id: g.u64(),
        detail_value: g.f64(),
        detail_index: g.i32(),
        error: g.u32(),
    })
}

/// A `LinkDown` response to `seq`, stamped `now_ns`.
fn link_down(seq: u64, now_ns: u64, silence_s: Option<f64>) -> CommandResponse {
    CommandResponse {
        stamp_ns: now_ns,
        request_seq: seq,
        detail_value: silence_s.unwrap_or(-1.0),
        error: ErrorCode::LinkDown as u32,
        ..CommandResponse::default()
    }
}

fn is_stop(kind: u32) -> bool {
    matches!(
        CommandKind::from_u32(kind),
        Some(CommandKind::Hold | CommandKind::EStop)
    )
}

/// Kinds after which the arm may move until a stop or the motion's end.
fn moves(kind: u32) -> bool {
    matches!(
        CommandKind::from_u32(kind),
        Some(
            CommandKind::MoveCartesian
                | CommandKind::MoveJoints
                | CommandKind::Resume
                | CommandKind::RunTask
                | CommandKind::FollowPath
        )
    )
}

/// What the command bridge did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CommandCounts {
    /// Requests that crossed and were answered.
    pub answered: u64,
    /// Refused or failed with `LinkDown` (or undecodable).
    pub refused: u64,
    /// Holds sent because a commanding peer was lost.
    pub holds_for_lost_peers: u64,
}

type DaemonClient = Client<Bus, CommandRequest, (), CommandResponse, ()>;
type Pending = PendingResponse<Bus, CommandRequest, (), CommandResponse, ()>;

struct InFlight {
    query: Option<Query>,
    pending: Pending,
    seq: u64,
    kind: u32,
    sender: u128,
    sent_ns: u64,
}

/// The robot's side: answers the remote links' queries through the daemon.
pub struct CommandIn {
    queryable: Queryable<FifoChannelHandler<Query>>,
    client: DaemonClient,
    in_flight: Vec<InFlight>,
    next_seq: u64,
    /// A peer whose accepted motion may still be running.
    commanding: Option<u128>,
    request_timeout_ns: u64,
    /// What it did.
    pub counts: CommandCounts,
}

/// The link's one error for set-up failures of the bridge.
fn bridge_err(what: &str, e: impl std::fmt::Display) -> crate::LinkError {
    crate::LinkError::Port {
        service: shm_schemas::services::COMMAND.to_string(),
        reason: format!("{what}: {e}"),
    }
}

impl CommandIn {
    /// Declares the queryable on `session` and a client of the daemon's
    /// command service on `node`.
    ///
    /// # Errors
    /// [`crate::LinkError::Port`] or [`crate::LinkError::Open`].
    pub fn open(
        node: &Node<Bus>,
        session: &zenoh::Session,
        request_timeout_ns: u64,
    ) -> Result<Self, crate::LinkError> {
        let client = shm_schemas::services::command(node)?
            .client_builder()
            .create()
            .map_err(|e| bridge_err("client", format!("{e:?}")))?;
        let queryable = session
            .declare_queryable(COMMAND_KEY)
            .wait()
            .map_err(|e| bridge_err("queryable", e))?;
        Ok(Self {
            queryable,
            client,
            in_flight: Vec::new(),
            next_seq: 0,
            commanding: None,
            request_timeout_ns,
            counts: CommandCounts::default(),
        })
    }

    fn send(&mut self, mut req: CommandRequest) -> Result<(Pending, u64), ()> {
        self.next_seq += 1;
        req.seq = self.next_seq;
        let seq = self.next_seq;
        self.client.send_copy(req).map(|p| (p, seq)).map_err(|_| ())
    }

    /// Takes new queries (up to the daemon's in-flight limit), hands back
    /// the daemon's answers, and holds the arm for a lost commanding peer.
    /// Never blocks.
    pub fn pump(&mut self, clocks: &Clocks, now_ns: u64) {
        // A commanding peer lost: hold on its behalf.
        if let Some(peer) = self.commanding
            && !clocks.alive(peer, now_ns)
        {
            self.commanding = None;
            let hold = CommandRequest {
                stamp_ns: now_ns,
                kind: CommandKind::Hold as u32,
                ..CommandRequest::default()
            };
            match self.send(hold) {
                Ok((pending, _)) => {
                    self.counts.holds_for_lost_peers += 1;
                    eprintln!(
                        "apprentice-link: the peer that commanded the last motion is lost \
                         (no heartbeat): hold sent; `resume` moves the arm again"
                    );
                    self.in_flight.push(InFlight {
                        query: None,
                        pending,
                        seq: 0,
                        kind: CommandKind::Hold as u32,
                        sender: 0,
                        sent_ns: now_ns,
                    });
                }
                Err(()) => {
                    // Retried next pump: the peer stays the commanding one.
                    self.commanding = Some(peer);
                    eprintln!("apprentice-link: cannot send the hold for a lost peer; retrying");
                }
            }
        }
        while self.in_flight.len() < MAX_IN_FLIGHT {
            let query = match self.queryable.try_recv() {
                Ok(Some(q)) => q,
                _ => break,
            };
            self.take(query, clocks, now_ns);
        }
        let mut i = 0;
        while i < self.in_flight.len() {
            let f = &self.in_flight[i];
            let answer = match f.pending.receive() {
                Ok(Some(r)) => Some(*r),
                Ok(None) if now_ns.saturating_sub(f.sent_ns) > self.request_timeout_ns => {
                    Some(CommandResponse {
                        stamp_ns: now_ns,
                        error: ErrorCode::Internal as u32,
                        ..CommandResponse::default()
                    })
                }
                Ok(None) => None,
                Err(_) => Some(CommandResponse {
                    stamp_ns: now_ns,
                    error: ErrorCode::Internal as u32,
                    ..CommandResponse::default()
                }),
            };
            let Some(mut r) = answer else {
                i += 1;
                continue;
            };
            let f = self.in_flight.swap_remove(i);
            if r.error == ErrorCode::Ok as u32 {
                if is_stop(f.kind) {
                    self.commanding = None;
                } else if moves(f.kind) && f.query.is_some() {
                    self.commanding = Some(f.sender);
                }
            }
            if let Some(q) = f.query {
                r.request_seq = f.seq;
                let _ = q.reply(q.key_expr().clone(), encode_response(&r)).wait();
                self.counts.answered += 1;
            }
        }
    }

    fn take(&mut self, query: Query, clocks: &Clocks, now_ns: u64) {
        let bytes = query.payload().map(|p| p.to_bytes().into_owned());
        let decoded = match bytes {
            Some(b) => decode_request(&b),
            None => Err("a command query without a payload".to_string()),
        };
        let (sender, mut req) = match decoded {
            Ok(d) => d,
            Err(e) => {
                self.counts.refused += 1;
                let _ = query.reply_err(e).wait();
                return;
            }
        };
        let seq = req.seq;
        match clocks.offset(sender, now_ns) {
            Some(off) => {
                req.stamp_ns = translate(req.stamp_ns, off);
                req.target.stamp_ns = translate(req.target.stamp_ns, off);
            }
            // A stop is never refused: it carries our clock.
            None if is_stop(req.kind) => req.stamp_ns = now_ns,
            None => {
                self.counts.refused += 1;
                let r = link_down(seq, now_ns, clocks.silence_s(now_ns));
                let _ = query
                    .reply(query.key_expr().clone(), encode_response(&r))
                    .wait();
                return;
            }
        }
        let kind = req.kind;
        match self.send(req) {
            Ok((pending, _)) => self.in_flight.push(InFlight {
                query: Some(query),
                pending,
                seq,
                kind,
                sender,
                sent_ns: now_ns,
            }),
            Err(()) => {
                self.counts.refused += 1;
                let r = CommandResponse {
                    stamp_ns: now_ns,
                    request_seq: seq,
                    error: ErrorCode::Internal as u32,
                    ..CommandResponse::default()
                };
                let _ = query
                    .reply(query.key_expr().clone(), encode_response(&r))
                    .wait();
            }
        }
    }
}

type Active = ActiveRequest<Bus, CommandRequest, (), CommandResponse, ()>;

/// The remote side: the local bus's command server, forwarding each
/// request to the robot's link.
pub struct CommandOut {
    server: Server<Bus, CommandRequest, (), CommandResponse, ()>,
    session: zenoh::Session,
    own_id: u128,
    waiting: Vec<(Active, FifoChannelHandler<Reply>)>,
    request_timeout: std::time::Duration,
    /// What it did.
    pub counts: CommandCounts,
}

impl CommandOut {
    /// Becomes the command server on `node`'s bus (refused if a daemon
    /// runs on this host: the remote role is for hosts without one).
    ///
    /// # Errors
    /// [`crate::LinkError::Port`] or [`crate::LinkError::Open`].
    pub fn open(
        node: &Node<Bus>,
        session: zenoh::Session,
        own_id: u128,
        request_timeout_ns: u64,
    ) -> Result<Self, crate::LinkError> {
        let server = shm_schemas::services::command(node)?
            .server_builder()
            .create()
            .map_err(|e| {
                bridge_err(
                    "server",
                    format!(
                        "{e:?} (the remote link serves the command service of its host's bus: \
                         is a daemon running on this host?)"
                    ),
                )
            })?;
        Ok(Self {
            server,
            session,
            own_id,
            waiting: Vec::new(),
            request_timeout: std::time::Duration::from_nanos(request_timeout_ns),
            counts: CommandCounts::default(),
        })
    }

    /// Forwards new requests and hands back the replies. Never blocks.
    pub fn pump(&mut self, clocks: &Clocks, now_ns: u64) {
        while let Ok(Some(active)) = self.server.receive() {
            let req = *active.payload();
            // No robot heard: say so now instead of after the timeout.
            if !clocks.any_alive(now_ns) {
                self.counts.refused += 1;
                let _ = active.send_copy(link_down(req.seq, now_ns, clocks.silence_s(now_ns)));
                continue;
            }
            let sent = self
                .session
                .get(COMMAND_KEY)
                .payload(encode_request(self.own_id, &req))
                .timeout(self.request_timeout)
                .wait();
            match sent {
                Ok(replies) => self.waiting.push((active, replies)),
                Err(_) => {
                    self.counts.refused += 1;
                    let _ = active.send_copy(link_down(req.seq, now_ns, clocks.silence_s(now_ns)));
                }
            }
        }
        let mut i = 0;
        while i < self.waiting.len() {
            let response = match self.waiting[i].1.try_recv() {
                Ok(None) => {
                    i += 1;
                    continue;
                }
                Ok(Some(reply)) => match reply.result() {
                    Ok(sample) => decode_response(&sample.payload().to_bytes()).ok(),
                    Err(_) => None,
                },
                // Closed without a reply: the query timed out.
                Err(_) => None,
            };
            let (active, _) = self.waiting.swap_remove(i);
            let seq = active.payload().seq;
            match response {
                Some(r) => {
                    self.counts.answered += 1;
                    let _ = active.send_copy(r);
                }
                None => {
                    self.counts.refused += 1;
                    let _ = active.send_copy(link_down(seq, now_ns, clocks.silence_s(now_ns)));
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requests_and_responses_survive_the_wire_field_by_field() {
        let mut r = CommandRequest {
            stamp_ns: 11,
            seq: 12,
            joint_count: 7,
            kind: CommandKind::MoveCartesian as u32,
            path_id: 13,
            ..CommandRequest::default()
        };
        r.target = CartesianTarget {
            stamp_ns: 21,
            seq: 22,
            base_p_target_m: [0.1, -0.2, 0.3],
            base_quat_target_xyzw: [0.0, 0.0, 0.6, 0.8],
            max_speed_m_s: 0.25,
            flags: 5,
            reserved: 0,
        };
        r.q_target_rad = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, -8.5];
        let wire = encode_request(u128::MAX - 1, &r);
        assert_eq!(wire.len(), REQUEST_BYTES);
        // The bus layout after the header, field for field (docs/SCHEMAS.md).
        assert_eq!(&wire[24..32], &11u64.to_le_bytes());
        assert_eq!(
            &wire[24 + 172..24 + 176],
            &(CommandKind::MoveCartesian as u32).to_le_bytes()
        );
        let (sender, back) = decode_request(&wire).unwrap();
        assert_eq!(sender, u128::MAX - 1);
        assert_eq!(back, r);
        let resp = CommandResponse {
            stamp_ns: 1,
            request_seq: 2,
            motion_id: 3,
            detail_value: -0.5,
            detail_index: -1,
            error: ErrorCode::StaleRequest as u32,
        };
        let wire = encode_response(&resp);
        assert_eq!(wire.len(), RESPONSE_BYTES);
        assert_eq!(decode_response(&wire).unwrap(), resp);
    }

    #[test]
    fn malformed_wire_bytes_are_refused_with_a_reason() {
        assert!(decode_request(&[0; 5]).unwrap_err().contains("5 bytes"));
        assert!(
            decode_request(&vec![0; REQUEST_BYTES])
                .unwrap_err()
                .contains("magic")
        );
        let mut w = encode_response(&CommandResponse::default());
        w[4] = 2;
        assert!(decode_response(&w).unwrap_err().contains("version 2"));
        // A request is not a response.
        let req = encode_request(1, &CommandRequest::default());
        assert!(decode_response(&req).is_err());
    }
}
