//! The two links' heartbeats, and from them each peer's liveness and a
//! conservative translation of its CLOCK_MONOTONIC stamps into ours.
//!
//! Two hosts' monotonic clocks are unrelated (each starts at its boot), so
//! a stamp that crosses the link means nothing to the receiver until it is
//! translated. Each link publishes a heartbeat every `heartbeat_ms` with
//! its clock and an echo of the last heartbeat it heard from its peer (that
//! peer's stamp, and how long it held it before this send). When our own
//! stamp comes back we know the round trip `rtt` and a *lower bound* of
//! the offset (ours minus the peer's):
//!
//! ```text
//!   we send at a1 (ours) ... peer receives, holds h, sends at p (its clock)
//!   ... we receive at a2 (ours).   The peer's send happened at a time s
//!   (ours) in [a1 + h, a2], so  offset = s - p  >=  a1 + h - p  = off_lo.
//! ```
//!
//! A peer stamp `t` translated as `t + off_lo` is never later than the true
//! time (ours) of that instant: every age computed from it is at least the
//! true age, at most `rtt` more; a heartbeat whose round trip exceeds
//! `max_rtt` gives no bound (a host that stalled, or a burst of queued
//! heartbeats after a frozen link, would make the ages that much too
//! old). The best (largest) bound of the last
//! [`WINDOW`] heartbeats is used (monotonic clocks drift by parts per
//! million: microseconds over the window). No heartbeat from a peer within
//! `peer_timeout`: the peer is lost, its estimate is dropped, and stamps
//! are not translated (the samples are not forwarded) until it returns.

/// The Zenoh key of the links' heartbeats.
pub const HEARTBEAT_KEY: &str = "apprentice/link/heartbeat";

/// Heartbeats whose offset bounds are kept per peer.
pub const WINDOW: usize = 64;

/// Most peers one link tracks (a robot's link and a few remote ones).
pub const MAX_PEERS: usize = 8;

/// First bytes of a heartbeat: "APHB", little-endian.
const HEARTBEAT_MAGIC: u32 = u32::from_le_bytes(*b"APHB");
/// Version of the heartbeat's layout.
const HEARTBEAT_VERSION: u16 = 1;

/// A link's heartbeat (64 bytes on the wire, little-endian, in order).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Heartbeat {
    /// The sending link's id (its Zenoh session id).
    pub sender_id: u128,
    /// The sender's CLOCK_MONOTONIC when it sent this, ns.
    pub sender_now_ns: u64,
    /// Whose heartbeat is echoed (0: none heard yet).
    pub echo_for: u128,
    /// That heartbeat's `sender_now_ns`.
    pub echo_ns: u64,
    /// How long the sender held it before this send, ns.
    pub echo_hold_ns: u64,
}

/// Size of a heartbeat on the wire.
pub const HEARTBEAT_BYTES: usize = 64;

impl Heartbeat {
    /// The wire bytes.
    pub fn encode(&self) -> [u8; HEARTBEAT_BYTES] {
        let mut b = [0u8; HEARTBEAT_BYTES];
        b[0..4].copy_from_slice(&HEARTBEAT_MAGIC.to_le_bytes());
        b[4..6].copy_from_slice(&HEARTBEAT_VERSION.to_le_bytes());
        b[8..24].copy_from_slice(&self.sender_id.to_le_bytes());
        b[24..32].copy_from_slice(&self.sender_now_ns.to_le_bytes());
        b[32..48].copy_from_slice(&self.echo_for.to_le_bytes());
        b[48..56].copy_from_slice(&self.echo_ns.to_le_bytes());
        b[56..64].copy_from_slice(&self.echo_hold_ns.to_le_bytes());
        b
    }

    /// From wire bytes.
    ///
    /// # Errors
    /// What is wrong with them (length, magic, version).
    pub fn decode(b: &[u8]) -> Result<Self, String> {
        if b.len() != HEARTBEAT_BYTES {
            return Err(format!(
                "heartbeat of {} bytes, expected {HEARTBEAT_BYTES}",
                b.len()
            ));
        }
        let u32_at = |i: usize| u32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
        let u64_at = |i: usize| {
            let mut a = [0u8; 8];
            a.copy_from_slice(&b[i..i + 8]);
            u64::from_le_bytes(a)
        };
        let u128_at = |i: usize| {
            let mut a = [0u8; 16];
            a.copy_from_slice(&b[i..i + 16]);
            u128::from_le_bytes(a)
        };
        if u32_at(0) != HEARTBEAT_MAGIC {
            return Err("not a heartbeat (magic)".to_string());
        }
        let version = u16::from_le_bytes([b[4], b[5]]);
        if version != HEARTBEAT_VERSION {
            return Err(format!(
                "heartbeat version {version}, this link speaks {HEARTBEAT_VERSION}"
            ));
        }
        Ok(Self {
            sender_id: u128_at(8),
            sender_now_ns: u64_at(24),
            echo_for: u128_at(32),
            echo_ns: u64_at(48),
            echo_hold_ns: u64_at(56),
        })
    }
}

/// What we know of one peer.
#[derive(Debug, Clone)]
struct Peer {
    id: u128,
    /// Its last heartbeat's clock, and when (ours) it arrived.
    last_sender_ns: u64,
    last_heard_ns: u64,
    /// Offset bounds (ours minus its) and their round trips, newest last.
    bounds: Vec<(i128, u64)>,
}

/// The peers heard, their liveness and clock offsets.
#[derive(Debug, Clone)]
pub struct Clocks {
    own_id: u128,
    peer_timeout_ns: u64,
    max_rtt_ns: u64,
    peers: Vec<Peer>,
}

/// A peer's offset estimate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Offset {
    /// Lower bound of (our clock - the peer's), ns.
    pub lower_ns: i128,
    /// Round trip of the heartbeat that gave it, ns (the bound's slack).
    pub rtt_ns: u64,
}

impl Clocks {
    /// For the link `own_id`; a peer silent for `peer_timeout_ns` is lost;
    /// a round trip over `max_rtt_ns` gives no offset bound.
    pub fn new(own_id: u128, peer_timeout_ns: u64, max_rtt_ns: u64) -> Self {
        Self {
            own_id,
            peer_timeout_ns,
            max_rtt_ns,
            peers: Vec::new(),
        }
    }

    /// Our heartbeat at `now_ns`, echoing the peer heard most recently.
    pub fn heartbeat(&self, now_ns: u64) -> Heartbeat {
        let echo = self.peers.iter().max_by_key(|p| p.last_heard_ns);
        Heartbeat {
            sender_id: self.own_id,
            sender_now_ns: now_ns,
            echo_for: echo.map_or(0, |p| p.id),
            echo_ns: echo.map_or(0, |p| p.last_sender_ns),
            echo_hold_ns: echo.map_or(0, |p| now_ns.saturating_sub(p.last_heard_ns)),
        }
    }

    /// A heartbeat `hb` arrived at `now_ns`. False if it was ignored (our
    /// own, or a new peer beyond [`MAX_PEERS`]).
    pub fn heard(&mut self, hb: &Heartbeat, now_ns: u64) -> bool {
        if hb.sender_id == self.own_id {
            return false;
        }
        self.forget_lost(now_ns);
        let i = match self.peers.iter().position(|p| p.id == hb.sender_id) {
            Some(i) => i,
            None if self.peers.len() < MAX_PEERS => {
                self.peers.push(Peer {
                    id: hb.sender_id,
                    last_sender_ns: 0,
                    last_heard_ns: 0,
                    bounds: Vec::with_capacity(WINDOW),
                });
                self.peers.len() - 1
            }
            None => return false,
        };
        let p = &mut self.peers[i];
        p.last_sender_ns = hb.sender_now_ns;
        p.last_heard_ns = now_ns;
        // Our own stamp came back: a round trip and an offset bound.
        if hb.echo_for == self.own_id && hb.echo_ns != 0 {
            let rtt = i128::from(now_ns) - i128::from(hb.echo_ns) - i128::from(hb.echo_hold_ns);
            if (0..=i128::from(self.max_rtt_ns)).contains(&rtt) {
                let lower = i128::from(hb.echo_ns) + i128::from(hb.echo_hold_ns)
                    - i128::from(hb.sender_now_ns);
                if p.bounds.len() == WINDOW {
                    p.bounds.remove(0);
                }
                // rtt is in 0..=max_rtt_ns, so it fits.
                p.bounds.push((lower, rtt as u64));
            }
        }
        true
    }

    /// Drops the peers silent for longer than the timeout.
    fn forget_lost(&mut self, now_ns: u64) {
        let timeout = self.peer_timeout_ns;
        self.peers
            .retain(|p| now_ns.saturating_sub(p.last_heard_ns) <= timeout);
    }

    /// Whether `peer` was heard within the timeout.
    pub fn alive(&self, peer: u128, now_ns: u64) -> bool {
        self.peers
            .iter()
            .any(|p| p.id == peer && now_ns.saturating_sub(p.last_heard_ns) <= self.peer_timeout_ns)
    }

    /// Whether any peer was heard within the timeout.
    pub fn any_alive(&self, now_ns: u64) -> bool {
        self.peers
            .iter()
            .any(|p| now_ns.saturating_sub(p.last_heard_ns) <= self.peer_timeout_ns)
    }

    /// Seconds since the last heartbeat of any peer (None: none heard, or
    /// forgotten after the timeout).
    pub fn silence_s(&self, now_ns: u64) -> Option<f64> {
        self.peers
            .iter()
            .map(|p| now_ns.saturating_sub(p.last_heard_ns))
            .min()
            .map(|ns| ns as f64 * 1e-9)
    }

    /// The offset estimate of a live `peer`.
    pub fn offset(&self, peer: u128, now_ns: u64) -> Option<Offset> {
        let p = self.peers.iter().find(|p| {
            p.id == peer && now_ns.saturating_sub(p.last_heard_ns) <= self.peer_timeout_ns
        })?;
        p.bounds
            .iter()
            .max_by_key(|b| b.0)
            .map(|&(lower_ns, rtt_ns)| Offset { lower_ns, rtt_ns })
    }

    /// The one live peer with an estimate, if there is exactly one (a
    /// stream's samples do not say which link sent them).
    pub fn sole_offset(&self, now_ns: u64) -> Option<Offset> {
        let mut live = self
            .peers
            .iter()
            .filter(|p| now_ns.saturating_sub(p.last_heard_ns) <= self.peer_timeout_ns);
        let p = live.next()?;
        if live.next().is_some() {
            return None;
        }
        self.offset(p.id, now_ns)
    }
}

/// `stamp_ns` of a peer translated into our clock by `offset` (never later
/// than the true instant); 0 stays 0 (unset), and the result saturates.
pub fn translate(stamp_ns: u64, offset: Offset) -> u64 {
    if stamp_ns == 0 {
        return 0;
    }
    let t = i128::from(stamp_ns) + offset.lower_ns;
    t.clamp(1, i128::from(u64::MAX)) as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two links whose clocks differ by `skew` (b = a + skew), exchanging
    /// heartbeats with one-way delays `ab` and `ba` and hold `h`.
    fn exchange(skew: i128, ab: u64, ba: u64, h: u64) -> (Clocks, u64) {
        let (a_id, b_id) = (1, 2);
        let mut a = Clocks::new(a_id, 1_000_000_000, 100_000_000);
        let mut b = Clocks::new(b_id, 1_000_000_000, 100_000_000);
        let b_clock = |a_ns: u64| (i128::from(a_ns) + skew) as u64;
        let mut t = 5_000_000_000u64; // a's clock
        for _ in 0..3 {
            let hb = a.heartbeat(t);
            t += ab;
            b.heard(&hb, b_clock(t));
            t += h;
            let hb = b.heartbeat(b_clock(t));
            t += ba;
            a.heard(&hb, t);
            t += 50_000_000;
        }
        (a, t)
    }

    #[test]
    fn a_translated_stamp_is_never_later_than_the_truth_and_late_by_at_most_the_round_trip() {
        for skew in [0i128, 7_000_000_000_000, -4_000_000_000] {
            for (ab, ba) in [(100_000, 100_000), (50_000, 900_000), (2_000_000, 10_000)] {
                let (a, now) = exchange(skew, ab, ba, 3_000_000);
                let off = a.offset(2, now).expect("an estimate after a round trip");
                assert_eq!(off.rtt_ns, ab + ba);
                // An instant of b's clock, in a's clock: the truth is t - skew.
                let b_stamp = (i128::from(now) + skew) as u64;
                let translated = i128::from(translate(b_stamp, off));
                let truth = i128::from(now);
                assert!(translated <= truth, "skew {skew}: later than the truth");
                assert!(
                    truth - translated <= i128::from(ab + ba),
                    "skew {skew}, {ab}/{ba}: off by {} ns",
                    truth - translated
                );
                // The slack is our heartbeat's one-way delay (the bound
                // takes it as zero).
                assert_eq!(truth - translated, i128::from(ab));
            }
        }
    }

    #[test]
    fn a_silent_peer_is_lost_with_its_estimate_and_one_heard_again_is_back() {
        let (mut a, now) = exchange(123_456, 100_000, 100_000, 0);
        assert!(a.alive(2, now) && a.sole_offset(now).is_some());
        let later = now + 1_000_000_001 + 50_000_000;
        assert!(!a.alive(2, later) && !a.any_alive(later));
        assert_eq!(a.offset(2, later), None);
        // Heard again, without an echo yet: alive, but no estimate until
        // our stamp comes back.
        let hb = Heartbeat {
            sender_id: 2,
            sender_now_ns: 9,
            ..Heartbeat::default()
        };
        assert!(a.heard(&hb, later));
        assert!(a.alive(2, later));
        assert_eq!(a.offset(2, later), None);
    }

    #[test]
    fn our_own_heartbeat_and_impossible_round_trips_are_ignored() {
        let mut a = Clocks::new(1, 1_000_000_000, 100_000_000);
        assert!(!a.heard(&a.heartbeat(10), 10));
        // An echo of a stamp from our future: negative round trip.
        let hb = Heartbeat {
            sender_id: 2,
            sender_now_ns: 5,
            echo_for: 1,
            echo_ns: 1_000,
            echo_hold_ns: 0,
        };
        assert!(a.heard(&hb, 500));
        assert_eq!(a.offset(2, 500), None);
        // The same echo back 100 ms + 1 ns later: a round trip over the
        // bound (a frozen peer's late echo); at the bound, one.
        assert!(a.heard(&hb, 1_000 + 100_000_001));
        assert_eq!(a.offset(2, 1_000 + 100_000_001), None);
        assert!(a.heard(&hb, 1_000 + 100_000_000));
        assert!(a.offset(2, 1_000 + 100_000_000).is_some());
    }

    #[test]
    fn heartbeats_survive_the_wire_and_garbage_is_named() {
        let hb = Heartbeat {
            sender_id: u128::MAX - 3,
            sender_now_ns: 42,
            echo_for: 7,
            echo_ns: u64::MAX,
            echo_hold_ns: 9,
        };
        assert_eq!(Heartbeat::decode(&hb.encode()), Ok(hb));
        assert!(
            Heartbeat::decode(&[0; 10])
                .unwrap_err()
                .contains("10 bytes")
        );
        assert!(Heartbeat::decode(&[0; 64]).unwrap_err().contains("magic"));
        let mut b = hb.encode();
        b[4] = 9;
        assert!(Heartbeat::decode(&b).unwrap_err().contains("version 9"));
    }
}
