//! A small little-endian CDR writer for the three ROS 2 messages the link
//! publishes (`sensor_msgs/msg/JointState`, `tf2_msgs/msg/TFMessage`,
//! `diagnostic_msgs/msg/DiagnosticArray`).
//!
//! The format is the one rmw_zenoh_cpp puts on the wire (Fast-CDR through
//! the rosidl typesupport, the same bytes as a DDS middleware's `cdr`):
//! plain CDR (XCDR1), little-endian, after the encapsulation header
//! `00 01 00 00`. Every primitive is aligned to its size (8 for `float64`,
//! 4 for `int32`/`uint32` and for the length words, 1 for `byte`), counted
//! from the first byte after the encapsulation header; padding is zero. A
//! `string` is its byte length plus one (`uint32`), its UTF-8 bytes and a
//! NUL; an unbounded sequence is its element count (`uint32`) and its
//! elements; a nested message adds no alignment of its own; nothing pads
//! the end. The golden bytes of the unit tests come from rosbags'
//! serialiser (`golden.json`), and the live check decodes and re-encodes
//! every payload with rosbags.
//!
//! The writer appends to a caller's buffer (reused sample after sample)
//! and cannot fail: a length beyond `u32::MAX` (never reached here: the
//! link writes at most a few kilobytes) would be written as `u32::MAX`.

/// `builtin_interfaces/msg/Time`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Time {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds, 0..1e9.
    pub nanosec: u32,
}

impl Time {
    /// A ROS time of `ns` nanoseconds since the clock's origin; `None`
    /// when the seconds do not fit `int32`.
    pub fn from_ns(ns: u64) -> Option<Self> {
        Some(Self {
            sec: i32::try_from(ns / 1_000_000_000).ok()?,
            nanosec: (ns % 1_000_000_000) as u32,
        })
    }
}

/// The encapsulation header of little-endian plain CDR.
pub const CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Appends one CDR message to a buffer.
#[derive(Debug)]
pub struct Writer<'a> {
    buf: &'a mut Vec<u8>,
    /// Where the body starts: the origin of the alignment.
    origin: usize,
}

fn len_u32(n: usize) -> u32 {
    u32::try_from(n).unwrap_or(u32::MAX)
}

impl<'a> Writer<'a> {
    /// Appends the encapsulation header; the body follows.
    pub fn new(buf: &'a mut Vec<u8>) -> Self {
        buf.extend_from_slice(&CDR_LE);
        let origin = buf.len();
        Self { buf, origin }
    }

    fn align(&mut self, n: usize) {
        let at = (self.buf.len() - self.origin) % n;
        if at != 0 {
            self.buf.resize(self.buf.len() + n - at, 0);
        }
    }

    /// `byte` / `uint8`.
    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }

    /// `int32`.
    pub fn i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// `uint32` (and the length words).
    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// `float64`.
    pub fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// `string`.
    pub fn string(&mut self, s: &str) {
        self.u32(len_u32(s.len().saturating_add(1)));
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }

    /// The element count of a sequence.
    pub fn count(&mut self, n: usize) {
        self.u32(len_u32(n));
    }

    /// `float64[]`.
    pub fn f64_seq(&mut self, v: &[f64]) {
        self.count(v.len());
        for &x in v {
            self.f64(x);
        }
    }

    /// `string[]`.
    pub fn string_seq<S: AsRef<str>>(&mut self, v: &[S]) {
        self.count(v.len());
        for s in v {
            self.string(s.as_ref());
        }
    }

    /// `std_msgs/msg/Header`.
    pub fn header(&mut self, stamp: Time, frame_id: &str) {
        self.i32(stamp.sec);
        self.u32(stamp.nanosec);
        self.string(frame_id);
    }
}

/// `sensor_msgs/msg/JointState`, appended to `buf`.
pub fn joint_state<S: AsRef<str>>(
    buf: &mut Vec<u8>,
    stamp: Time,
    frame_id: &str,
    name: &[S],
    position: &[f64],
    velocity: &[f64],
    effort: &[f64],
) {
    let mut w = Writer::new(buf);
    w.header(stamp, frame_id);
    w.string_seq(name);
    w.f64_seq(position);
    w.f64_seq(velocity);
    w.f64_seq(effort);
}

/// One `geometry_msgs/msg/TransformStamped`.
#[derive(Debug, Clone, PartialEq)]
pub struct Transform<'s> {
    /// `header.stamp`.
    pub stamp: Time,
    /// `header.frame_id`: the parent frame.
    pub frame_id: &'s str,
    /// `child_frame_id`.
    pub child_frame_id: &'s str,
    /// `transform.translation` x y z, m.
    pub translation: [f64; 3],
    /// `transform.rotation` x y z w.
    pub rotation: [f64; 4],
}

/// `tf2_msgs/msg/TFMessage`, appended to `buf`.
pub fn tf_message(buf: &mut Vec<u8>, transforms: &[Transform<'_>]) {
    let mut w = Writer::new(buf);
    w.count(transforms.len());
    for t in transforms {
        w.header(t.stamp, t.frame_id);
        w.string(t.child_frame_id);
        for v in t.translation {
            w.f64(v);
        }
        for v in t.rotation {
            w.f64(v);
        }
    }
}

/// One `diagnostic_msgs/msg/DiagnosticStatus`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct DiagnosticStatus {
    /// `level`: [`DiagnosticStatus::OK`], `WARN`, `ERROR` or `STALE`.
    pub level: u8,
    /// `name`.
    pub name: String,
    /// `message`.
    pub message: String,
    /// `hardware_id`.
    pub hardware_id: String,
    /// `values`: `diagnostic_msgs/msg/KeyValue` (key, value).
    pub values: Vec<(String, String)>,
}

impl DiagnosticStatus {
    /// `OK`.
    pub const OK: u8 = 0;
    /// `WARN`.
    pub const WARN: u8 = 1;
    /// `ERROR`.
    pub const ERROR: u8 = 2;
    /// `STALE`.
    pub const STALE: u8 = 3;
}

/// `diagnostic_msgs/msg/DiagnosticArray`, appended to `buf`.
pub fn diagnostic_array(
    buf: &mut Vec<u8>,
    stamp: Time,
    frame_id: &str,
    status: &[DiagnosticStatus],
) {
    let mut w = Writer::new(buf);
    w.header(stamp, frame_id);
    w.count(status.len());
    for s in status {
        w.u8(s.level);
        w.string(&s.name);
        w.string(&s.message);
        w.string(&s.hardware_id);
        w.count(s.values.len());
        for (k, v) in &s.values {
            w.string(k);
            w.string(v);
        }
    }
}

#[cfg(test)]
mod tests {
    //! Against rosbags' serialiser: `golden.json` (written by
    //! `rt_tests/ros2_golden.py` with rosbags' ROS 2 Jazzy typestore).

    use super::*;
    use serde_json::Value;

    const GOLDEN: &str = include_str!("golden.json");

    fn s(v: &Value) -> &str {
        v.as_str().expect("a string")
    }

    fn fs(v: &Value) -> Vec<f64> {
        v.as_array()
            .expect("an array")
            .iter()
            .map(|x| x.as_f64().expect("a number"))
            .collect()
    }

    fn time(v: &Value) -> Time {
        Time {
            sec: v["sec"].as_i64().expect("sec") as i32,
            nanosec: v["nanosec"].as_u64().expect("nanosec") as u32,
        }
    }

    fn encode(ty: &str, m: &Value) -> Vec<u8> {
        let mut buf = Vec::new();
        match ty {
            "sensor_msgs/msg/JointState" => {
                let names: Vec<&str> = m["name"].as_array().unwrap().iter().map(s).collect();
                joint_state(
                    &mut buf,
                    time(&m["header"]["stamp"]),
                    s(&m["header"]["frame_id"]),
                    &names,
                    &fs(&m["position"]),
                    &fs(&m["velocity"]),
                    &fs(&m["effort"]),
                );
            }
            "tf2_msgs/msg/TFMessage" => {
                let ts: Vec<Transform<'_>> = m["transforms"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|t| Transform {
                        stamp: time(&t["header"]["stamp"]),
                        frame_id: s(&t["header"]["frame_id"]),
                        child_frame_id: s(&t["child_frame_id"]),
                        translation: fs(&t["transform"]["translation"]).try_into().unwrap(),
                        rotation: fs(&t["transform"]["rotation"]).try_into().unwrap(),
                    })
                    .collect();
                tf_message(&mut buf, &ts);
            }
            "diagnostic_msgs/msg/DiagnosticArray" => {
                let status: Vec<DiagnosticStatus> = m["status"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|d| DiagnosticStatus {
                        level: d["level"].as_u64().unwrap() as u8,
                        name: s(&d["name"]).to_owned(),
                        message: s(&d["message"]).to_owned(),
                        hardware_id: s(&d["hardware_id"]).to_owned(),
                        values: d["values"]
                            .as_array()
                            .unwrap()
                            .iter()
                            .map(|kv| (s(&kv["key"]).to_owned(), s(&kv["value"]).to_owned()))
                            .collect(),
                    })
                    .collect();
                diagnostic_array(
                    &mut buf,
                    time(&m["header"]["stamp"]),
                    s(&m["header"]["frame_id"]),
                    &status,
                );
            }
            other => panic!("golden.json has a type this test does not know: {other}"),
        }
        buf
    }

    fn hex(b: &[u8]) -> String {
        b.iter().map(|x| format!("{x:02x}")).collect()
    }

    #[test]
    fn the_writer_matches_rosbags_bytes() {
        let golden: Value = serde_json::from_str(GOLDEN).expect("golden.json is JSON");
        let cases = golden["cdr_cases"].as_array().expect("cdr_cases");
        assert!(cases.len() >= 5, "{} cases", cases.len());
        for c in cases {
            let ty = s(&c["type"]);
            assert_eq!(
                hex(&encode(ty, &c["message"])),
                s(&c["cdr_hex"]),
                "{}: {ty}",
                s(&c["name"])
            );
        }
    }

    #[test]
    fn alignment_counts_from_the_body() {
        let mut buf = vec![0xAA; 3];
        let mut w = Writer::new(&mut buf);
        w.u8(7);
        w.f64(1.0);
        assert_eq!(&buf[3..7], &CDR_LE);
        // 3 foreign bytes, the header, one byte, 7 of padding, 8.
        assert_eq!(buf.len(), 3 + 4 + 1 + 7 + 8);
        assert!(buf[8..15].iter().all(|&b| b == 0));
    }

    #[test]
    fn ros_times_refuse_what_int32_cannot_hold() {
        assert_eq!(
            Time::from_ns(12_345_678_901),
            Some(Time {
                sec: 12,
                nanosec: 345_678_901
            })
        );
        assert_eq!(Time::from_ns((i32::MAX as u64 + 1) * 1_000_000_000), None);
        assert_eq!(Time::from_ns(u64::MAX), None);
    }
}
