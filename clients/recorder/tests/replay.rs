//! `apprentice-replay` against the real bus: samples written to an MCAP
//! file by the recorder's own writer are republished on a fresh prefix and
//! received byte for byte, as fast as possible and with their timing; a
//! service whose only publisher slot is taken is refused; bad files are
//! refused with what and where.

mod common;

use std::sync::Arc;
use std::time::Duration;

use apprentice_recorder::catalog::Service;
use apprentice_recorder::foxglove::{RobotInfo, SceneInfo};
use apprentice_recorder::layout::bytes_of;
use apprentice_recorder::record::{Received, Recording, RecordingOptions, Sample};
use apprentice_recorder::stats::Counters;
use common::*;
use iceoryx2::prelude::*;
use shm_schemas::services;
use shm_schemas::{
    CameraFrameHeader, GraspOutcome, IkCycleTrace, JointState, ObstacleTracks, PosePath, TaskModel,
    trace_flags,
};

const CAMERA_W: u32 = 6;
const CAMERA_H: u32 = 2;

/// Writes `samples` (log time, sample) with the recorder's writer.
fn write_file(samples: &[(u64, Sample)]) -> Vec<u8> {
    let robot = RobotInfo::new(
        apprentice_daemon::robot::RobotModel::builtin("panda").unwrap(),
        apprentice_daemon::robot::PANDA_URDF,
    )
    .unwrap();
    let world =
        apprentice_sim_world::config::WorldConfig::default_with(&Default::default()).unwrap();
    let mut services: Vec<Service> = samples.iter().map(|(_, s)| s.service()).collect();
    services.sort();
    services.dedup();
    let options = RecordingOptions {
        format: Default::default(),
        ros2_stamp_offset_ns: 0,
        services,
        chunk_period_ns: 100_000_000,
        zstd_level: 0,
        camera_view_every: 1,
        start_ns: 1,
        wall_minus_monotonic_ns: 0,
        metadata: vec![],
        attachments: vec![],
    };
    let counters = Arc::new(Counters::default());
    let mut rec = Recording::new(
        std::io::Cursor::new(Vec::new()),
        &options,
        robot,
        SceneInfo::from_world(&world),
        counters,
    )
    .unwrap();
    for (log_time_ns, sample) in samples {
        rec.write(&Received {
            log_time_ns: *log_time_ns,
            sample: sample.clone(),
        })
        .unwrap();
    }
    rec.finish(u64::MAX / 2).unwrap().1.into_inner()
}

fn joint_state(i: u64) -> JointState {
    let mut s = JointState {
        stamp_ns: 5_000_000_000 + 4_000_000 * i,
        seq: i + 1,
        joint_count: 7,
        last_command_seq: 3 * i,
        ..Default::default()
    };
    s.q_rad[..7].copy_from_slice(&apprentice_daemon::robot::PANDA_READY_RAD);
    s.q_rad[0] += 1e-3 * i as f64;
    s.tau_nm[3] = -(i as f64);
    s
}

fn obstacle_tracks(i: u64) -> ObstacleTracks {
    let mut t = ObstacleTracks {
        stamp_ns: 5_000_000_000 + 20_000_000 * i,
        seq: i + 1,
        source_frame_stamp_ns: 4_990_000_000 + 20_000_000 * i,
        count: 3,
        ..Default::default()
    };
    for (k, o) in t.tracks[..3].iter_mut().enumerate() {
        o.base_p_m = [0.5 + 0.05 * k as f64, -0.2 + 0.01 * i as f64, 0.0];
        o.base_v_m_s = [0.0, 0.45, 0.0];
        o.position_sigma_m = 0.004 * (k + 1) as f64;
        o.velocity_sigma_m_s = 0.03;
        o.radius_m = 0.06;
        o.height_m = 0.2;
        o.measured_stamp_ns = t.source_frame_stamp_ns;
        o.id = 100 + k as u32;
        o.class_id = (k % 2) as u32;
    }
    // The last slot, beyond `count`, keeps what the publisher left there.
    t.tracks[shm_schemas::MAX_TRACKED_OBSTACLES - 1].id = 0xdead;
    t
}

/// The exact bytes of a sample, as an exact channel carries them.
fn exact_bytes(s: &Sample) -> Vec<u8> {
    match s {
        Sample::JointState(v) => bytes_of(v).to_vec(),
        Sample::GraspOutcome(v) => bytes_of(v).to_vec(),
        Sample::PosePath(v) => bytes_of(&**v).to_vec(),
        Sample::TaskModel(v) => bytes_of(&**v).to_vec(),
        Sample::ObstacleTracks(v) => bytes_of(&**v).to_vec(),
        Sample::TraceIk(v) => bytes_of(v).to_vec(),
        Sample::Camera { header, pixels } => {
            let mut b = bytes_of(header).to_vec();
            b.extend_from_slice(pixels);
            b
        }
        other => panic!("not used here: {other:?}"),
    }
}

fn save(test: &str, buf: &[u8]) -> std::path::PathBuf {
    let p = temp_mcap(test);
    std::fs::write(&p, buf).unwrap();
    p
}

fn run_replay(prefix: &str, file: &std::path::Path, extra: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_apprentice-replay"))
        .arg(file)
        .arg("--bus-prefix")
        .arg(prefix)
        .args(extra)
        .output()
        .expect("run apprentice-replay")
}

/// Per service no more samples than its readers buffer (4; the camera and
/// the task model 2), so a reader that subscribed before the replay gets
/// every one of them however fast they come.
#[test]
fn replay_as_fast_as_possible_delivers_the_recorded_bytes() {
    let mut samples = Vec::new();
    let mut t = 1_000_000_000u64;
    for i in 0..4 {
        t += 3_000_000;
        samples.push((t, Sample::JointState(joint_state(i))));
        t += 1_000_000;
        samples.push((
            t,
            Sample::GraspOutcome(GraspOutcome {
                stamp_ns: t - 10,
                seq: i + 1,
                trial_id: 10 + i,
                reward: 0.5 - 0.25 * i as f64,
                result: 1 + i as u32,
                ..Default::default()
            }),
        ));
        let mut path = PosePath {
            stamp_ns: t - 5,
            seq: i + 1,
            path_id: i + 1,
            dt_ns: 20_000_000,
            pose_count: 2,
            ..Default::default()
        };
        path.poses[1].base_p_ee_m = [0.4, 0.1 * i as f64, 0.3];
        samples.push((t + 1, Sample::PosePath(Box::new(path))));
        samples.push((t + 1, Sample::ObstacleTracks(Box::new(obstacle_tracks(i)))));
        if i < 2 {
            let header = CameraFrameHeader {
                stamp_ns: t - 20,
                seq: i + 1,
                width_px: CAMERA_W,
                height_px: CAMERA_H,
                stride_bytes: 3 * CAMERA_W,
                ..Default::default()
            };
            let pixels = (0..(3 * CAMERA_W * CAMERA_H) as u64)
                .map(|k| (k * 7 + i) as u8)
                .collect();
            samples.push((t + 2, Sample::Camera { header, pixels }));
            let mut m = TaskModel {
                stamp_ns: t - 30,
                seq: i + 1,
                model_id: 100 + i,
                point_count: 2,
                ..Default::default()
            };
            m.set_point(1, [0.5, 0.0, 0.2]);
            samples.push((t + 3, Sample::TaskModel(Box::new(m))));
        }
    }
    let file = save("afap", &write_file(&samples));

    let prefix = unique_prefix("replay_afap");
    let config = services::bus_config(Some(&prefix)).unwrap();
    let node = services::node::<ipc::Service>("replay-test", &config).unwrap();
    let js = services::joint_state(&node)
        .unwrap()
        .subscriber_builder()
        .create()
        .unwrap();
    let go = services::grasp_outcome(&node)
        .unwrap()
        .subscriber_builder()
        .create()
        .unwrap();
    let pp = services::pose_path(&node)
        .unwrap()
        .subscriber_builder()
        .create()
        .unwrap();
    let cam = services::camera_top(&node)
        .unwrap()
        .subscriber_builder()
        .create()
        .unwrap();
    let ot = services::obstacle_tracks(&node)
        .unwrap()
        .subscriber_builder()
        .create()
        .unwrap();
    let tm = services::task_model(&node)
        .unwrap()
        .subscriber_builder()
        .create()
        .unwrap();

    // Samples of a publisher that has gone cannot be received: drain while
    // the replay runs (it keeps its ports 2 s after the last sample).
    let mut child = Guard(Some(
        std::process::Command::new(env!("CARGO_BIN_EXE_apprentice-replay"))
            .arg(&file)
            .args(["--bus-prefix", &prefix, "--as-fast-as-possible", "--json"])
            .args(["--linger", "2"])
            .stdout(std::process::Stdio::piped())
            .spawn()
            .unwrap(),
    ));
    let mut got: Vec<(Service, Vec<u8>)> = Vec::new();
    let drain = |got: &mut Vec<(Service, Vec<u8>)>| {
        while let Some(s) = js.receive().unwrap() {
            got.push((Service::JointState, bytes_of(s.payload()).to_vec()));
        }
        while let Some(s) = go.receive().unwrap() {
            got.push((Service::GraspOutcome, bytes_of(s.payload()).to_vec()));
        }
        while let Some(s) = pp.receive().unwrap() {
            got.push((Service::PosePath, bytes_of(s.payload()).to_vec()));
        }
        while let Some(s) = cam.receive().unwrap() {
            let mut b = bytes_of(s.user_header()).to_vec();
            b.extend_from_slice(s.payload());
            got.push((Service::CameraTop, b));
        }
        while let Some(s) = tm.receive().unwrap() {
            got.push((Service::TaskModel, bytes_of(s.payload()).to_vec()));
        }
        while let Some(s) = ot.receive().unwrap() {
            got.push((Service::ObstacleTracks, bytes_of(s.payload()).to_vec()));
        }
    };
    let done = wait_for(Duration::from_secs(60), || {
        drain(&mut got);
        got.len() == samples.len()
    });
    let (status, stdout) = wait(&mut child, Duration::from_secs(30));
    let _ = std::fs::remove_file(&file);
    assert!(status.success(), "{status}");
    assert!(done, "received {} of {} samples", got.len(), samples.len());
    let summary: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(summary["published"], samples.len());
    assert_eq!(summary["file_end"]["end"], "complete");
    assert_eq!(summary["pace"], "as_fast_as_possible");
    for service in [
        Service::JointState,
        Service::GraspOutcome,
        Service::PosePath,
        Service::CameraTop,
        Service::TaskModel,
        Service::ObstacleTracks,
    ] {
        let want: Vec<Vec<u8>> = samples
            .iter()
            .filter(|(_, s)| s.service() == service)
            .map(|(_, s)| exact_bytes(s))
            .collect();
        let have: Vec<Vec<u8>> = got
            .iter()
            .filter(|(s, _)| *s == service)
            .map(|(_, b)| b.clone())
            .collect();
        assert_eq!(have.len(), want.len(), "{service}");
        assert!(have == want, "{service}: the received bytes differ");
    }
}

/// Obstacle tracks and the IK traces that name them, written by the
/// recorder's writer and read back as the replay and re-execution read
/// files: same bytes, same times, schemas of this build.
#[test]
fn obstacle_tracks_and_the_ik_traces_naming_them_read_back_byte_for_byte() {
    let mut samples = Vec::new();
    for i in 0..10u64 {
        let tracks = obstacle_tracks(i);
        samples.push((
            7_000_000_000 + 20_000_000 * i,
            Sample::ObstacleTracks(Box::new(tracks)),
        ));
        samples.push((
            7_000_000_100 + 20_000_000 * i,
            Sample::TraceIk(IkCycleTrace {
                stamp_ns: tracks.stamp_ns + 1,
                seq: i + 1,
                tracks_seq: tracks.seq,
                flags: trace_flags::HAS_TRACKS,
                ..Default::default()
            }),
        ));
    }
    let buf = write_file(&samples);
    let mut got: Vec<(Service, u64, u64, Vec<u8>)> = Vec::new();
    let report = apprentice_recorder::replay::read_exact(&buf, &Service::ALL, |m| {
        got.push((m.service, m.log_time_ns, m.publish_time_ns, m.data.to_vec()));
        Ok(())
    })
    .unwrap();
    assert_eq!(
        report.file_end,
        apprentice_recorder::replay::FileEnd::Complete
    );
    assert_eq!(report.messages, samples.len() as u64);
    assert_eq!(got.len(), samples.len());
    for ((service, log, publish, data), (want_log, want)) in got.iter().zip(&samples) {
        assert_eq!(*service, want.service());
        assert_eq!(*log, *want_log);
        assert_eq!(*publish, want.stamp_ns());
        assert!(*data == exact_bytes(want), "{service} seq {}", want.seq());
    }
    let tracks: Vec<ObstacleTracks> = got
        .iter()
        .filter(|(s, ..)| *s == Service::ObstacleTracks)
        .map(|(.., d)| apprentice_recorder::layout::from_bytes(d).unwrap())
        .collect();
    assert_eq!(tracks.len(), 10);
    assert_eq!(tracks[4], obstacle_tracks(4));
    assert_eq!(tracks[4].active().len(), 3);
    // The channel is named and described for non-Rust readers.
    let summary = mcap::Summary::read(&buf).unwrap().unwrap();
    let channel = summary
        .channels
        .values()
        .find(|c| c.topic == "/apprentice/obstacle_tracks")
        .expect("an obstacle tracks channel");
    let schema = channel.schema.as_ref().unwrap();
    assert_eq!(schema.name, "apprentice::ObstacleTracks/1");
    let doc: serde_json::Value = serde_json::from_slice(&schema.data).unwrap();
    assert_eq!(doc["size_bytes"], 3104);
    assert_eq!(doc["iceoryx2_payload"], "apprentice::ObstacleTracks/1");
}

/// 40 joint states 10 ms apart, replayed at speed 2 into a recorder on a
/// fresh prefix: the recorder's exact channel holds the same bytes, and the
/// replay took at least the scaled span.
#[test]
fn paced_replay_into_a_recorder_reproduces_the_exact_channel() {
    let n = 40u64;
    let samples: Vec<(u64, Sample)> = (0..n)
        .map(|i| {
            (
                2_000_000_000 + 10_000_000 * i,
                Sample::JointState(joint_state(i)),
            )
        })
        .collect();
    let file = save("paced", &write_file(&samples));
    let prefix = unique_prefix("replay_paced");
    let out = temp_mcap("paced_out");
    let mut rec = start_recorder(
        &prefix,
        &out,
        &["--services", "joint_state", "--retry-ms", "20", "--json"],
    );
    let replay = run_replay(
        &prefix,
        &file,
        &["--speed", "2", "--wait-for-readers", "30", "--json"],
    );
    let _ = std::fs::remove_file(&file);
    assert!(
        replay.status.success(),
        "{}",
        String::from_utf8_lossy(&replay.stderr)
    );
    let summary: serde_json::Value = serde_json::from_slice(&replay.stdout).unwrap();
    assert_eq!(summary["published"], n);
    assert_eq!(summary["services"][0]["subscribers"], 1);
    let span = summary["recorded_span_s"].as_f64().unwrap();
    assert!((span - 0.39).abs() < 1e-9, "{span}");
    assert!(
        summary["duration_s"].as_f64().unwrap() >= span / 2.0 - 1e-3,
        "{summary}"
    );
    assert!(summary["lateness_ns"]["p50"].as_u64().is_some());
    std::thread::sleep(Duration::from_millis(200));
    signal(&rec, libc::SIGTERM);
    let (status, _) = wait(&mut rec, Duration::from_secs(30));
    assert!(status.success());
    let buf = std::fs::read(&out).unwrap();
    let _ = std::fs::remove_file(&out);
    let (msgs, err) = read_messages(&buf);
    assert!(err.is_none(), "{err:?}");
    let recorded: Vec<&[u8]> = msgs
        .iter()
        .filter(|m| m.topic == "/apprentice/joint_state")
        .map(|m| m.data.as_slice())
        .collect();
    let want: Vec<Vec<u8>> = samples.iter().map(|(_, s)| exact_bytes(s)).collect();
    assert_eq!(recorded.len(), want.len());
    for (i, (a, b)) in recorded.iter().zip(&want).enumerate() {
        assert!(*a == b.as_slice(), "sample {i} differs");
    }
    // publish_time is still each sample's own stamp.
    for (m, (_, s)) in msgs
        .iter()
        .filter(|m| m.topic == "/apprentice/joint_state")
        .zip(&samples)
    {
        let Sample::JointState(js) = s else {
            unreachable!()
        };
        assert_eq!(m.publish_time, js.stamp_ns);
    }
}

#[test]
fn replay_refuses_a_joint_state_publisher_slot_that_is_taken() {
    let samples = vec![(10, Sample::JointState(joint_state(0)))];
    let file = save("taken", &write_file(&samples));
    let prefix = unique_prefix("replay_taken");
    let config = services::bus_config(Some(&prefix)).unwrap();
    let node = services::node::<ipc::Service>("replay-test-servo", &config).unwrap();
    let factory = services::joint_state(&node).unwrap();
    let _servo = factory.publisher_builder().create().unwrap();
    let out = run_replay(&prefix, &file, &[]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("apprentice/joint_state") && err.contains("allows 1 publisher"),
        "{err}"
    );
    // Left out with --services: nothing else to replay, said so.
    let out = run_replay(&prefix, &file, &["--services", "grasp/*"]);
    let _ = std::fs::remove_file(&file);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no exact channel of"), "{err}");
}

#[test]
fn bad_and_truncated_files_are_refused_with_what_and_where() {
    let prefix = unique_prefix("replay_bad");
    let junk = save("junk", b"this is not a recording");
    let out = run_replay(&prefix, &junk, &[]);
    let _ = std::fs::remove_file(&junk);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("not an MCAP file"));

    let missing = temp_mcap("missing");
    let out = run_replay(&prefix, &missing, &[]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains(&*missing.display().to_string()));

    // Cut inside the first chunk: nothing readable, the offset named.
    let samples: Vec<(u64, Sample)> = (0..5)
        .map(|i| (100 + i, Sample::JointState(joint_state(i))))
        .collect();
    let buf = write_file(&samples);
    let summary = mcap::Summary::read(&buf).unwrap().unwrap();
    let first_chunk = summary.chunk_indexes[0].chunk_start_offset as usize;
    let cut = save("cut", &buf[..first_chunk + 40]);
    let out = run_replay(&prefix, &cut, &[]);
    let _ = std::fs::remove_file(&cut);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(&format!("byte offset {first_chunk}")) && err.contains("truncated"),
        "{err}"
    );
}
