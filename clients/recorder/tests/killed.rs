//! A recorder killed with SIGKILL mid-recording leaves a file whose closed
//! chunks a linear reader (`mcap::MessageStream`, no summary needed) still
//! reads: every message up to the last closed chunk, intact.

mod common;

use std::time::{Duration, Instant};

use common::*;
use iceoryx2::prelude::*;
use shm_schemas::JointState;
use shm_schemas::services;

#[test]
fn recorder_killed_mid_write_leaves_its_closed_chunks_readable() {
    let prefix = unique_prefix("kill");
    let out = temp_mcap("kill");
    let mut rec = start_recorder(
        &prefix,
        &out,
        &["--chunk-period-ms", "100", "--retry-ms", "50"],
    );
    let config = services::bus_config(Some(&prefix)).unwrap();
    let node = services::node::<ipc::Service>("recorder-kill-test", &config).unwrap();
    let factory = services::joint_state(&node).unwrap();
    let publisher = factory.publisher_builder().create().unwrap();
    assert!(
        wait_for(Duration::from_secs(20), || {
            factory.dynamic_config().number_of_subscribers() >= 1
        }),
        "the recorder did not subscribe"
    );
    // 250 Hz for 1.5 s, then kill the recorder while it still records.
    let start = Instant::now();
    let mut seq = 0u64;
    while start.elapsed() < Duration::from_millis(1500) {
        seq += 1;
        let mut s = JointState {
            stamp_ns: apprentice_daemon::rt::monotonic_ns(),
            seq,
            joint_count: 7,
            ..Default::default()
        };
        s.q_rad[0] = seq as f64 * 1e-3;
        publisher.send_copy(s).unwrap();
        std::thread::sleep(Duration::from_millis(4));
    }
    signal(&rec, libc::SIGKILL);
    let (status, _) = wait(&mut rec, Duration::from_secs(10));
    assert!(!status.success());

    let buf = std::fs::read(&out).unwrap();
    let _ = std::fs::remove_file(&out);
    // No footer: the summary is missing.
    assert!(mcap::Summary::read(&buf).is_err() || mcap::Summary::read(&buf).unwrap().is_none());
    let (msgs, _end) = read_messages(&buf);
    let states: Vec<JointState> = msgs
        .iter()
        .filter(|m| m.topic == "/apprentice/joint_state")
        .map(|m| decode(&m.data))
        .collect();
    // Chunks closed every 100 ms over ~1.5 s of samples: most are readable.
    assert!(
        states.len() as u64 >= seq / 3,
        "only {} of {seq} samples readable",
        states.len()
    );
    // Intact and in order: consecutive sequence numbers, right contents.
    for w in states.windows(2) {
        assert_eq!(w[1].seq, w[0].seq + 1);
    }
    for s in &states {
        assert_eq!(s.q_rad[0], s.seq as f64 * 1e-3);
    }
    // The JSON views of the readable chunks parse and satisfy their schemas.
    assert!(check_json_messages(&msgs) >= states.len());
    // Metadata written at the start survived too.
    let mut saw_metadata = false;
    for r in
        mcap::read::LinearReader::new_with_options(&buf, mcap::read::Options::IgnoreEndMagic.into())
            .unwrap()
    {
        match r {
            Ok(mcap::records::Record::Metadata(m)) if m.name == "apprentice.recorder" => {
                saw_metadata = true
            }
            Ok(_) => {}
            Err(_) => break,
        }
    }
    assert!(saw_metadata);
}
