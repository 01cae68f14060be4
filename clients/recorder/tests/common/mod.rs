//! Shared helpers of the recorder's process tests: bus prefixes, the child
//! guard, and reading MCAP files back with the Rust `mcap` reader.

#![allow(dead_code)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

static COUNTER: AtomicU32 = AtomicU32::new(0);

/// A bus prefix no other test or process uses.
pub fn unique_prefix(test: &str) -> String {
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    format!("rec_{test}_{}_{n}_", std::process::id())
}

/// A fresh output path in the system temp directory.
pub fn temp_mcap(test: &str) -> PathBuf {
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let p = std::env::temp_dir().join(format!(
        "apprentice_recorder_{test}_{}_{n}.mcap",
        std::process::id()
    ));
    let _ = std::fs::remove_file(&p);
    p
}

/// Kills the child if the test panics before it ended.
pub struct Guard(pub Option<Child>);

impl Drop for Guard {
    fn drop(&mut self) {
        if let Some(c) = self.0.as_mut() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Starts the recorder on `prefix` writing `out`, with extra arguments.
pub fn start_recorder(prefix: &str, out: &Path, extra: &[&str]) -> Guard {
    let child = Command::new(env!("CARGO_BIN_EXE_apprentice-recorder"))
        .arg("--bus-prefix")
        .arg(prefix)
        .arg("-o")
        .arg(out)
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("start apprentice-recorder");
    Guard(Some(child))
}

/// Sends `signal` to the child.
pub fn signal(guard: &Guard, signal: libc::c_int) {
    let pid = guard.0.as_ref().expect("child").id() as libc::pid_t;
    // SAFETY: plain syscall on our own child's pid.
    unsafe { libc::kill(pid, signal) };
}

/// Waits for the child to exit (at most `limit`) and returns its exit
/// status and stdout.
pub fn wait(guard: &mut Guard, limit: Duration) -> (std::process::ExitStatus, String) {
    let deadline = Instant::now() + limit;
    let mut child = guard.0.take().expect("child");
    loop {
        if let Some(status) = child.try_wait().expect("try_wait") {
            let mut out = String::new();
            if let Some(mut s) = child.stdout.take() {
                use std::io::Read;
                let _ = s.read_to_string(&mut out);
            }
            return (status, out);
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!("the recorder did not exit within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Polls `cond` every 10 ms until it holds or `limit` passes.
pub fn wait_for(limit: Duration, mut cond: impl FnMut() -> bool) -> bool {
    let deadline = Instant::now() + limit;
    while Instant::now() < deadline {
        if cond() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    cond()
}

/// One message read back.
#[derive(Debug, Clone)]
pub struct Msg {
    pub topic: String,
    pub schema_name: String,
    pub schema_encoding: String,
    pub schema_data: Vec<u8>,
    pub message_encoding: String,
    pub log_time: u64,
    pub publish_time: u64,
    pub data: Vec<u8>,
}

/// Reads messages with the linear `MessageStream`, stopping at the first
/// error (a truncated file ends in one). Returns the messages and whether
/// an error ended the stream. Panics if a message's channel has no schema.
pub fn read_messages(buf: &[u8]) -> (Vec<Msg>, Option<String>) {
    let stream = match mcap::MessageStream::new(buf) {
        Ok(s) => s,
        Err(e) => return (Vec::new(), Some(e.to_string())),
    };
    let mut out = Vec::new();
    for m in stream {
        match m {
            Ok(m) => {
                let schema = m
                    .channel
                    .schema
                    .as_ref()
                    .unwrap_or_else(|| panic!("channel {} has no schema", m.channel.topic));
                out.push(Msg {
                    topic: m.channel.topic.clone(),
                    schema_name: schema.name.clone(),
                    schema_encoding: schema.encoding.clone(),
                    schema_data: schema.data.to_vec(),
                    message_encoding: m.channel.message_encoding.clone(),
                    log_time: m.log_time,
                    publish_time: m.publish_time,
                    data: m.data.to_vec(),
                });
            }
            Err(e) => return (out, Some(e.to_string())),
        }
    }
    (out, None)
}

/// Checks every JSON message against its channel's JSON schema (parsed
/// once per schema); panics with the topic and the violation.
pub fn check_json_messages(msgs: &[Msg]) -> usize {
    let mut schemas: BTreeMap<String, serde_json::Value> = BTreeMap::new();
    let mut n = 0;
    for m in msgs.iter().filter(|m| m.message_encoding == "json") {
        assert_eq!(m.schema_encoding, "jsonschema", "{}", m.topic);
        let schema = schemas.entry(m.topic.clone()).or_insert_with(|| {
            serde_json::from_slice(&m.schema_data)
                .unwrap_or_else(|e| panic!("{}: schema is not JSON: {e}", m.topic))
        });
        assert_eq!(
            schema["title"], m.schema_name,
            "{}: the schema's title is its name",
            m.topic
        );
        let v: serde_json::Value = serde_json::from_slice(&m.data)
            .unwrap_or_else(|e| panic!("{}: message is not JSON: {e}", m.topic));
        if let Err(e) = apprentice_recorder::check::check(schema, &v) {
            panic!(
                "{}: message breaks its schema {}: {e}",
                m.topic, m.schema_name
            );
        }
        n += 1;
    }
    n
}

/// Counts per topic.
pub fn counts(msgs: &[Msg]) -> BTreeMap<String, usize> {
    let mut c = BTreeMap::new();
    for m in msgs {
        *c.entry(m.topic.clone()).or_insert(0) += 1;
    }
    c
}

/// A `#[repr(C)]` value from the front of an exact message's bytes.
pub fn decode<T: Copy>(data: &[u8]) -> T {
    assert!(data.len() >= core::mem::size_of::<T>(), "message too short");
    // SAFETY: the length is checked; the payload types are plain integers
    // and floats, valid for any bit pattern; `read_unaligned` copes with
    // the Vec's alignment.
    unsafe { core::ptr::read_unaligned(data.as_ptr().cast::<T>()) }
}
