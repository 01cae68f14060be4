//! A little-endian CDR encoder for the ROS 2 messages the recorder writes.
//!
//! The wire format is the one ROS 2's DDS middlewares (and rosbag2 files)
//! use for `cdr` messages: plain CDR (XCDR1), little-endian, after the
//! 4-byte encapsulation header `00 01 00 00` (`CDR_LE`, no options). Every
//! primitive is aligned to its own size (8 for `float64`, 4 for `int32` /
//! `uint32` and the length words, 1 for `byte`), counted from the first
//! byte after the encapsulation header; padding bytes are zero. A `string`
//! is its byte length plus one (`uint32`), the UTF-8 bytes and a NUL; an
//! unbounded sequence is its element count (`uint32`) and the elements; a
//! fixed array is its elements only; a nested message adds no alignment of
//! its own. An empty sequence of 8-byte elements is its count alone (no
//! padding for elements that are not there), and nothing pads the end of a
//! message: both as rosbags' serialiser (the golden bytes of the unit test
//! below) and the ROS 2 middlewares write them.
//!
//! The encoders take the message as plain Rust values ([`Header`],
//! [`TransformStamped`], [`DiagnosticStatus`], ...) and append to a byte
//! vector; they cannot fail (every length the recorder writes is bounded
//! far below `u32::MAX`; a longer one would be written as `u32::MAX`, never
//! a panic).

/// `builtin_interfaces/msg/Time`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Time {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds, 0..1e9.
    pub nanosec: u32,
}

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Header {
    /// `stamp`.
    pub stamp: Time,
    /// `frame_id`.
    pub frame_id: String,
}

/// `sensor_msgs/msg/JointState`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct JointState {
    /// `header`.
    pub header: Header,
    /// `name`.
    pub name: Vec<String>,
    /// `position`, rad (or m).
    pub position: Vec<f64>,
    /// `velocity`.
    pub velocity: Vec<f64>,
    /// `effort`.
    pub effort: Vec<f64>,
}

/// `geometry_msgs/msg/TransformStamped`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TransformStamped {
    /// `header` (`frame_id`: the parent frame).
    pub header: Header,
    /// `child_frame_id`.
    pub child_frame_id: String,
    /// `transform.translation` x y z, m.
    pub translation: [f64; 3],
    /// `transform.rotation` x y z w.
    pub rotation: [f64; 4],
}

/// `geometry_msgs/msg/PoseStamped`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PoseStamped {
    /// `header`.
    pub header: Header,
    /// `pose.position` x y z, m.
    pub position: [f64; 3],
    /// `pose.orientation` x y z w.
    pub orientation: [f64; 4],
}

/// `diagnostic_msgs/msg/DiagnosticStatus`.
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
    /// `values`: `diagnostic_msgs/msg/KeyValue` pairs (key, value).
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

/// `diagnostic_msgs/msg/DiagnosticArray`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct DiagnosticArray {
    /// `header`.
    pub header: Header,
    /// `status`.
    pub status: Vec<DiagnosticStatus>,
}

/// The encapsulation header of little-endian plain CDR.
pub const ENCAPSULATION_CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Appends one CDR message to a byte vector.
#[derive(Debug)]
pub struct CdrWriter<'a> {
    buf: &'a mut Vec<u8>,
    /// Where the CDR body starts (alignment origin).
    origin: usize,
}

fn len_u32(n: usize) -> u32 {
    u32::try_from(n).unwrap_or(u32::MAX)
}

impl<'a> CdrWriter<'a> {
    /// Appends the encapsulation header; the body follows.
    pub fn new(buf: &'a mut Vec<u8>) -> Self {
        buf.extend_from_slice(&ENCAPSULATION_CDR_LE);
        let origin = buf.len();
        Self { buf, origin }
    }

    fn align(&mut self, n: usize) {
        let pad = (n - (self.buf.len() - self.origin) % n) % n;
        self.buf.resize(self.buf.len() + pad, 0);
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

    /// `uint32`.
    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// `float64`.
    pub fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// `string`: length with the NUL, bytes, NUL.
    pub fn string(&mut self, s: &str) {
        self.u32(len_u32(s.len().saturating_add(1)));
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }

    /// A sequence's element count.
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
    pub fn string_seq(&mut self, v: &[String]) {
        self.count(v.len());
        for s in v {
            self.string(s);
        }
    }

    /// `builtin_interfaces/msg/Time`.
    pub fn time(&mut self, t: Time) {
        self.i32(t.sec);
        self.u32(t.nanosec);
    }

    /// `std_msgs/msg/Header`.
    pub fn header(&mut self, h: &Header) {
        self.time(h.stamp);
        self.string(&h.frame_id);
    }

    /// `geometry_msgs/msg/Vector3` or `Point`.
    pub fn xyz(&mut self, v: [f64; 3]) {
        for x in v {
            self.f64(x);
        }
    }

    /// `geometry_msgs/msg/Quaternion`.
    pub fn xyzw(&mut self, q: [f64; 4]) {
        for x in q {
            self.f64(x);
        }
    }
}

/// Appends `sensor_msgs/msg/JointState`.
pub fn joint_state(buf: &mut Vec<u8>, m: &JointState) {
    let mut w = CdrWriter::new(buf);
    w.header(&m.header);
    w.string_seq(&m.name);
    w.f64_seq(&m.position);
    w.f64_seq(&m.velocity);
    w.f64_seq(&m.effort);
}

fn transform_stamped(w: &mut CdrWriter<'_>, t: &TransformStamped) {
    w.header(&t.header);
    w.string(&t.child_frame_id);
    w.xyz(t.translation);
    w.xyzw(t.rotation);
}

/// Appends `tf2_msgs/msg/TFMessage`.
pub fn tf_message(buf: &mut Vec<u8>, transforms: &[TransformStamped]) {
    let mut w = CdrWriter::new(buf);
    w.count(transforms.len());
    for t in transforms {
        transform_stamped(&mut w, t);
    }
}

/// Appends `geometry_msgs/msg/PoseStamped`.
pub fn pose_stamped(buf: &mut Vec<u8>, m: &PoseStamped) {
    let mut w = CdrWriter::new(buf);
    w.header(&m.header);
    w.xyz(m.position);
    w.xyzw(m.orientation);
}

/// Appends `diagnostic_msgs/msg/DiagnosticArray`.
pub fn diagnostic_array(buf: &mut Vec<u8>, m: &DiagnosticArray) {
    let mut w = CdrWriter::new(buf);
    w.header(&m.header);
    w.count(m.status.len());
    for s in &m.status {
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
    //! The encoder against golden bytes from rosbags' CDR serialiser
    //! (`tests/data/ros2_cdr_golden.json`, written by
    //! `tests/ros2_cdr_golden.py`): the same messages, byte for byte.

    use super::*;
    use serde_json::Value;

    const GOLDEN: &str = include_str!("../../tests/data/ros2_cdr_golden.json");

    fn s(v: &Value) -> String {
        v.as_str().expect("a string").to_owned()
    }

    fn f(v: &Value) -> f64 {
        v.as_f64().expect("a number")
    }

    fn fs(v: &Value) -> Vec<f64> {
        v.as_array().expect("an array").iter().map(f).collect()
    }

    fn arr<const N: usize>(v: &Value) -> [f64; N] {
        fs(v).try_into().expect("the array's length")
    }

    fn header(v: &Value) -> Header {
        Header {
            stamp: Time {
                sec: v["stamp"]["sec"].as_i64().expect("sec") as i32,
                nanosec: v["stamp"]["nanosec"].as_u64().expect("nanosec") as u32,
            },
            frame_id: s(&v["frame_id"]),
        }
    }

    fn encode(ty: &str, m: &Value) -> Vec<u8> {
        let mut buf = Vec::new();
        match ty {
            "sensor_msgs/msg/JointState" => joint_state(
                &mut buf,
                &JointState {
                    header: header(&m["header"]),
                    name: m["name"].as_array().unwrap().iter().map(s).collect(),
                    position: fs(&m["position"]),
                    velocity: fs(&m["velocity"]),
                    effort: fs(&m["effort"]),
                },
            ),
            "tf2_msgs/msg/TFMessage" => {
                let ts: Vec<TransformStamped> = m["transforms"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|t| TransformStamped {
                        header: header(&t["header"]),
                        child_frame_id: s(&t["child_frame_id"]),
                        translation: arr(&t["transform"]["translation"]),
                        rotation: arr(&t["transform"]["rotation"]),
                    })
                    .collect();
                tf_message(&mut buf, &ts)
            }
            "geometry_msgs/msg/PoseStamped" => pose_stamped(
                &mut buf,
                &PoseStamped {
                    header: header(&m["header"]),
                    position: arr(&m["pose"]["position"]),
                    orientation: arr(&m["pose"]["orientation"]),
                },
            ),
            "diagnostic_msgs/msg/DiagnosticArray" => diagnostic_array(
                &mut buf,
                &DiagnosticArray {
                    header: header(&m["header"]),
                    status: m["status"]
                        .as_array()
                        .unwrap()
                        .iter()
                        .map(|d| DiagnosticStatus {
                            level: d["level"].as_u64().unwrap() as u8,
                            name: s(&d["name"]),
                            message: s(&d["message"]),
                            hardware_id: s(&d["hardware_id"]),
                            values: d["values"]
                                .as_array()
                                .unwrap()
                                .iter()
                                .map(|kv| (s(&kv["key"]), s(&kv["value"])))
                                .collect(),
                        })
                        .collect(),
                },
            ),
            other => panic!("the golden file has a type the test does not know: {other}"),
        }
        buf
    }

    fn hex(b: &[u8]) -> String {
        b.iter().map(|x| format!("{x:02x}")).collect()
    }

    #[test]
    fn encoder_matches_rosbags_golden_bytes() {
        let golden: Value = serde_json::from_str(GOLDEN).expect("the golden file is JSON");
        let cases = golden["cases"].as_array().expect("cases");
        assert!(cases.len() >= 6, "{} cases", cases.len());
        for c in cases {
            let ty = c["type"].as_str().unwrap();
            let got = hex(&encode(ty, &c["message"]));
            assert_eq!(
                got,
                c["cdr_hex"].as_str().unwrap(),
                "{}: {ty}",
                c["name"].as_str().unwrap()
            );
        }
    }

    #[test]
    fn alignment_counts_from_after_the_encapsulation_header() {
        let mut buf = vec![0xAA; 3];
        let mut w = CdrWriter::new(&mut buf);
        w.u8(7);
        w.f64(1.0);
        assert_eq!(&buf[..3], &[0xAA; 3]);
        assert_eq!(&buf[3..7], &ENCAPSULATION_CDR_LE);
        // One byte, 7 of padding to the 8-byte boundary of the body, 8.
        assert_eq!(buf.len(), 7 + 1 + 7 + 8);
        assert_eq!(&buf[8..15], &[0; 7]);
    }
}
