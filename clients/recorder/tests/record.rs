//! Runs the real `apprentice-recorder` against publishers of every service
//! on a private bus prefix and reads the file back with the Rust `mcap`
//! reader: every channel has a schema, every JSON message satisfies its
//! schema, the counts equal what was published, publish_time is each
//! sample's stamp_ns, the exact bytes decode to the published samples, and
//! the metadata, attachment and statistics are there.

mod common;

use std::collections::BTreeMap;
use std::time::Duration;

use common::*;
use iceoryx2::prelude::*;
use shm_schemas::services;
use shm_schemas::{
    CameraFrameHeader, DaemonStatus, DemoRequest, GraspDemonstration, GraspOutcome, GraspTrial,
    IkCycleTrace, JointCommand, JointState, MpcPlan, ObstacleTracks, PosePath, TaskCycleTrace,
    TaskModel, TaskSetpoint, WorldTruth, trace_flags,
};

/// Samples published per service.
const N: u64 = 40;
/// Time between two rounds of samples: well inside the subscribers'
/// buffers (4 samples, 2 camera frames) for a recorder polling every 1 ms.
const ROUND: Duration = Duration::from_millis(10);
/// Camera image of the test, px.
const W: u32 = 8;
const H: u32 = 4;

fn stamp(service: u64, i: u64) -> u64 {
    1_000_000_000 * (service + 1) + 4_000_000 * i + 17
}

type CameraPublisher = iceoryx2::port::publisher::Publisher<ipc::Service, [u8], CameraFrameHeader>;

/// A publisher of W x H frames.
fn camera_publisher(
    f: &iceoryx2::service::port_factory::publish_subscribe::PortFactory<
        ipc::Service,
        [u8],
        CameraFrameHeader,
    >,
) -> CameraPublisher {
    f.publisher_builder()
        .initial_max_slice_len((H * W * 3) as usize)
        .create()
        .unwrap()
}

/// The header of test frame `i` (W x H, a camera 1.5 m above the table).
fn camera_header(i: u64) -> CameraFrameHeader {
    CameraFrameHeader {
        stamp_ns: stamp(4, i),
        seq: i + 1,
        width_px: W,
        height_px: H,
        stride_bytes: 3 * W,
        fx_px: 10.0,
        fy_px: 10.0,
        cx_px: 3.5,
        cy_px: 1.5,
        base_p_camera_m: [0.5, 0.0, 1.5],
        base_quat_camera_xyzw: [1.0, 0.0, 0.0, 0.0],
        ..Default::default()
    }
}

fn joint_state(i: u64) -> JointState {
    let mut s = JointState {
        stamp_ns: stamp(0, i),
        seq: i + 1,
        joint_count: 7,
        status_flags: 0,
        last_command_seq: i,
        ..Default::default()
    };
    for j in 0..7 {
        s.q_rad[j] = apprentice_daemon::robot::PANDA_READY_RAD[j] + 0.001 * i as f64;
        s.qd_rad_s[j] = 0.01 * j as f64;
        s.tau_nm[j] = -0.5 * j as f64;
    }
    s
}

/// The obstacle tracks of round `i`: two tracks in use, the rest zero.
fn obstacle_tracks(i: u64) -> ObstacleTracks {
    let mut t = ObstacleTracks {
        stamp_ns: stamp(12, i),
        seq: i + 1,
        source_frame_stamp_ns: stamp(4, i),
        count: 2,
        ..Default::default()
    };
    for (k, o) in t.tracks[..2].iter_mut().enumerate() {
        o.base_p_m = [0.6 - 0.1 * k as f64, 0.01 * i as f64, 0.0];
        o.base_v_m_s = [0.0, 0.45, 0.0];
        o.position_sigma_m = 0.01;
        o.velocity_sigma_m_s = 0.05;
        o.radius_m = 0.05;
        o.height_m = 0.15 + 0.1 * k as f64;
        o.measured_stamp_ns = stamp(4, i);
        o.id = 7 + k as u32;
        o.class_id = k as u32;
    }
    t
}

/// The grasp-task and path samples of round `i`.
pub fn grasp_samples(
    i: u64,
) -> (
    PosePath,
    GraspTrial,
    GraspOutcome,
    DemoRequest,
    GraspDemonstration,
) {
    let mut p = PosePath {
        stamp_ns: stamp(7, i),
        seq: i + 1,
        path_id: i + 1,
        dt_ns: 20_000_000,
        pose_count: 4,
        ..Default::default()
    };
    for (k, q) in p.poses[..4].iter_mut().enumerate() {
        q.base_p_ee_m = [0.4 + 0.01 * k as f64, 0.001 * i as f64, 0.3];
        q.hand_opening = 1.0 - 0.25 * k as f64;
    }
    let mut t = GraspTrial {
        stamp_ns: stamp(8, i),
        seq: i + 1,
        trial_id: i + 1,
        phase: shm_schemas::grasp_phase::BEGIN,
        ..Default::default()
    };
    t.scene.object_base_p_m = [0.5, 0.1 * i as f64];
    let o = GraspOutcome {
        stamp_ns: stamp(9, i),
        seq: i + 1,
        trial_id: i + 1,
        reward: 1.0 - 0.01 * i as f64,
        result: shm_schemas::GraspResult::Grasped as u32,
        samples: 100 + i,
        ..Default::default()
    };
    let r = DemoRequest {
        stamp_ns: stamp(10, i),
        seq: i + 1,
        request_id: i + 1,
        object_base_p_m: [0.5, 0.0],
        trial: i,
        degraded_value: if i == 0 { f64::NAN } else { 0.5 },
        teacher_seed: 42 + i,
    };
    let mut d = GraspDemonstration {
        stamp_ns: stamp(11, i),
        seq: i + 1,
        request_id: i + 1,
        sample_count: 3,
        ..Default::default()
    };
    for (k, s) in d.samples[..3].iter_mut().enumerate() {
        s.t_s = 0.01 * k as f64;
        s.base_p_m = [0.3, 0.1 * k as f64, 0.2];
        s.opening = 0.5;
    }
    (p, t, o, r, d)
}

#[test]
fn recording_of_every_service_reads_back_complete_and_valid() {
    let prefix = unique_prefix("all");
    let out = temp_mcap("all");
    let t_start_ns = apprentice_daemon::rt::monotonic_ns();
    // The recorder starts first: the services appear later.
    let mut rec = start_recorder(
        &prefix,
        &out,
        &["--json", "--seed-info", "world=3", "--retry-ms", "50"],
    );

    let config = services::bus_config(Some(&prefix)).unwrap();
    let node = services::node::<ipc::Service>("recorder-test", &config).unwrap();
    let js_f = services::joint_state(&node).unwrap();
    let jc_f = services::joint_command(&node).unwrap();
    let sp_f = services::task_setpoint(&node).unwrap();
    let ot_f = services::obstacle_tracks(&node).unwrap();
    let st_f = services::status(&node).unwrap();
    let cam_f = services::camera_top(&node).unwrap();
    let wt_f = services::world_truth(&node).unwrap();
    let tm_f = services::task_model(&node).unwrap();
    let pp_f = services::pose_path(&node).unwrap();
    let gt_f = services::grasp_trial(&node).unwrap();
    let go_f = services::grasp_outcome(&node).unwrap();
    let dr_f = services::demo_request(&node).unwrap();
    let gd_f = services::grasp_demonstration(&node).unwrap();
    let ti_f = services::trace_ik(&node).unwrap();
    let tt_f = services::trace_task(&node).unwrap();
    let mp_f = services::mpc_plan(&node).unwrap();
    let js = js_f.publisher_builder().create().unwrap();
    let jc = jc_f.publisher_builder().create().unwrap();
    let sp = sp_f.publisher_builder().create().unwrap();
    let ot = ot_f.publisher_builder().create().unwrap();
    let st = st_f.publisher_builder().create().unwrap();
    let frame_len = (H * W * 3) as usize;
    let cam = camera_publisher(&cam_f);
    let wt = wt_f.publisher_builder().create().unwrap();
    let tm = tm_f.publisher_builder().create().unwrap();
    let pp = pp_f.publisher_builder().create().unwrap();
    let gt = gt_f.publisher_builder().create().unwrap();
    let go = go_f.publisher_builder().create().unwrap();
    let dr = dr_f.publisher_builder().create().unwrap();
    let gd = gd_f.publisher_builder().create().unwrap();
    let ti = ti_f.publisher_builder().create().unwrap();
    let tt = tt_f.publisher_builder().create().unwrap();
    let mp = mp_f.publisher_builder().create().unwrap();

    let subscribed = wait_for(Duration::from_secs(20), || {
        [
            js_f.dynamic_config().number_of_subscribers(),
            jc_f.dynamic_config().number_of_subscribers(),
            sp_f.dynamic_config().number_of_subscribers(),
            ot_f.dynamic_config().number_of_subscribers(),
            st_f.dynamic_config().number_of_subscribers(),
            cam_f.dynamic_config().number_of_subscribers(),
            wt_f.dynamic_config().number_of_subscribers(),
            tm_f.dynamic_config().number_of_subscribers(),
            pp_f.dynamic_config().number_of_subscribers(),
            gt_f.dynamic_config().number_of_subscribers(),
            go_f.dynamic_config().number_of_subscribers(),
            dr_f.dynamic_config().number_of_subscribers(),
            gd_f.dynamic_config().number_of_subscribers(),
            ti_f.dynamic_config().number_of_subscribers(),
            tt_f.dynamic_config().number_of_subscribers(),
            mp_f.dynamic_config().number_of_subscribers(),
        ]
        .iter()
        .all(|&n| n >= 1)
    });
    assert!(
        subscribed,
        "the recorder did not subscribe to every service"
    );
    // The recorder's subscribers connect to our publishers on their first
    // send; nothing was sent before, so no history sample interferes.

    let mut published_states = Vec::new();
    let mut published_models = Vec::new();
    let mut published_grasp = Vec::new();
    let mut published_traces = Vec::new();
    let mut published_task_traces = Vec::new();
    let mut published_tracks = Vec::new();
    let mut published_plans = Vec::new();
    for i in 0..N {
        let s = joint_state(i);
        js.send_copy(s).unwrap();
        published_states.push(s);
        let mut c = JointCommand {
            stamp_ns: stamp(1, i),
            seq: i + 1,
            joint_count: 7,
            ..Default::default()
        };
        c.q_rad[..7].copy_from_slice(&s.q_rad[..7]);
        jc.send_copy(c).unwrap();
        sp.send_copy(TaskSetpoint {
            stamp_ns: stamp(2, i),
            seq: i + 1,
            base_p_ee_m: [0.4, 0.01 * i as f64, 0.3],
            ..Default::default()
        })
        .unwrap();
        let tracks = obstacle_tracks(i);
        ot.send_copy(tracks).unwrap();
        published_tracks.push(tracks);
        st.send_copy(DaemonStatus {
            stamp_ns: stamp(3, i),
            seq: i + 1,
            ik_cycles: 10 * i,
            ssm_separation_m: 0.3 - 0.001 * i as f64,
            ssm_speed_scale: 0.5,
            perception_frames_late: i,
            ..Default::default()
        })
        .unwrap();
        let mut frame = cam.loan_slice_uninit(frame_len).unwrap();
        *frame.user_header_mut() = camera_header(i);
        let pixels: Vec<u8> = (0..frame_len).map(|k| (k as u64 + i) as u8).collect();
        frame.write_from_slice(&pixels).send().unwrap();
        let mut truth = WorldTruth {
            stamp_ns: stamp(5, i),
            seq: i + 1,
            obstacle_count: 1,
            object_base_p_m: [0.45, 0.2, 0.0],
            goal_base_p_m: [0.45, -0.25, 0.0],
            ee_base_p_m: [0.4, 0.0, 0.5],
            min_separation_m: 0.2,
            ..Default::default()
        };
        truth.obstacles[0].active = 1;
        truth.obstacles[0].base_p_m = [0.6, 0.01 * i as f64, 0.0];
        truth.obstacles[0].radius_m = 0.05;
        truth.obstacles[0].height_m = 0.15;
        wt.send_copy(truth).unwrap();
        let mut model = TaskModel {
            stamp_ns: stamp(6, i),
            seq: i + 1,
            model_id: i + 1,
            period_ns: 20_000_000,
            point_count: 3,
            class_count: 1,
            ..Default::default()
        };
        model.set_point(0, [0.4, 0.0, 0.3]);
        model.set_point(1, [0.45, 0.05, 0.3]);
        model.set_point(2, [0.5, 0.1, 0.3]);
        tm.send_copy(model).unwrap();
        published_models.push(model.model_id);
        let (p, t, o, r, d) = grasp_samples(i);
        pp.send_copy(p).unwrap();
        gt.send_copy(t).unwrap();
        go.send_copy(o).unwrap();
        dr.send_copy(r).unwrap();
        gd.send_copy(d).unwrap();
        let ik_trace = IkCycleTrace {
            stamp_ns: stamp(7, i),
            seq: i + 1,
            joint_state_seq: i + 1,
            output_seq: i + 1,
            tracks_seq: i + 1,
            flags: trace_flags::HAS_JOINT_STATE | trace_flags::HAS_OUTPUT | trace_flags::HAS_TRACKS,
            ..Default::default()
        };
        ti.send_copy(ik_trace).unwrap();
        published_traces.push(ik_trace);
        let task_trace = TaskCycleTrace {
            stamp_ns: stamp(8, i),
            seq: i + 1,
            output_seq: i + 1,
            motion_q_rad: [0.1 * i as f64; shm_schemas::MAX_JOINTS],
            flags: trace_flags::HAS_OUTPUT,
            speed_scale: 1.0 - 0.01 * i as f64,
            ..Default::default()
        };
        tt.send_copy(task_trace).unwrap();
        let mut plan = MpcPlan {
            stamp_ns: stamp(9, i),
            seq: i + 1,
            motion_id: 3,
            step_ns: 20_000_000,
            point_count: 4,
            flags: shm_schemas::plan_flags::SOLVED,
            ..Default::default()
        };
        for k in 0..4 {
            plan.base_p_m[3 * k..3 * k + 3].copy_from_slice(&[0.4, 0.01 * k as f64, 0.3]);
        }
        mp.send_copy(plan).unwrap();
        published_plans.push(plan);
        published_task_traces.push(task_trace);
        published_grasp.push((p, t, o, r, d));
        std::thread::sleep(ROUND);
    }
    // One malformed frame: the header says 8x4 RGB8, the payload is short.
    let mut bad = cam.loan_slice_uninit(frame_len - 5).unwrap();
    *bad.user_header_mut() = CameraFrameHeader {
        stamp_ns: stamp(4, N),
        seq: N + 1,
        width_px: W,
        height_px: H,
        stride_bytes: 3 * W,
        ..Default::default()
    };
    bad.write_from_slice(&vec![0u8; frame_len - 5])
        .send()
        .unwrap();
    std::thread::sleep(Duration::from_millis(300));

    signal(&rec, libc::SIGTERM);
    let (status, stdout) = wait(&mut rec, Duration::from_secs(30));
    assert!(status.success(), "recorder exit status {status}");

    // The exit summary: one JSON object.
    let summary: serde_json::Value = serde_json::from_str(stdout.trim()).expect("one JSON object");
    assert_eq!(summary["complete"], true);
    // The writer's own cost and the queue's high-water mark are reported.
    assert!(summary["writer_cpu_s"].as_f64().unwrap() > 0.0, "{summary}");
    let peak = summary["queue_peak"].as_u64().unwrap();
    assert!((1..=4096).contains(&peak), "{summary}");
    for s in summary["services"].as_array().unwrap() {
        let want = if s["service"] == services::CAMERA_TOP {
            N + 1
        } else {
            N
        };
        assert_eq!(s["written"], want, "{s}");
        assert_eq!(s["received"], want, "{s}");
        assert_eq!(s["bus_gaps"], 0, "{s}");
        assert_eq!(s["queue_drops"], 0, "{s}");
    }

    let buf = std::fs::read(&out).unwrap();
    let _ = std::fs::remove_file(&out);
    // A complete file: summary with every channel and a schema for each.
    let file_summary = mcap::Summary::read(&buf)
        .unwrap()
        .expect("a summary section");
    assert!(
        file_summary.channels.len() >= 17,
        "{}",
        file_summary.channels.len()
    );
    for c in file_summary.channels.values() {
        let schema = c
            .schema
            .as_ref()
            .unwrap_or_else(|| panic!("{} has no schema", c.topic));
        assert!(!schema.data.is_empty(), "{}: empty schema", c.topic);
    }

    let (msgs, err) = read_messages(&buf);
    assert!(err.is_none(), "{err:?}");
    let json_checked = check_json_messages(&msgs);
    assert!(json_checked > 0);
    let c = counts(&msgs);
    let n = N as usize;
    let want: BTreeMap<&str, usize> = BTreeMap::from([
        ("/apprentice/joint_state", n),
        ("/apprentice/joint_command", n),
        ("/apprentice/task_setpoint", n),
        ("/apprentice/obstacle_tracks", n),
        ("/apprentice/status", n),
        ("/apprentice/camera/top", n + 1),
        ("/apprentice/world/truth", n),
        ("/apprentice/task_model", n),
        ("/apprentice/joint_state/joints", n),
        ("/apprentice/joint_state/flange_pose", n),
        ("/apprentice/joint_command/joints", n),
        ("/apprentice/task_setpoint/pose", n),
        ("/apprentice/camera/top/image", n),
        ("/apprentice/camera/top/calibration", n),
        ("/apprentice/world/truth/scene", n),
        ("/apprentice/task_model/nominal_path", n),
        ("/tf", 2 * n),
        ("/apprentice/motion/path", n),
        ("/apprentice/motion/path/poses", n),
        ("/apprentice/motion/path/scene", n),
        ("/apprentice/grasp/trial", n),
        ("/apprentice/grasp/outcome", n),
        ("/apprentice/grasp/outcome/view", n),
        ("/apprentice/grasp/demo_request", n),
        ("/apprentice/grasp/demonstration", n),
        ("/apprentice/grasp/demonstration/scene", n),
        ("/apprentice/trace/ik", n),
        ("/apprentice/trace/task", n),
        ("/apprentice/obstacle_tracks/scene", n),
        ("/apprentice/mpc_plan", n),
        ("/apprentice/mpc_plan/scene", n),
    ]);
    for (topic, count) in &want {
        assert_eq!(c.get(*topic).copied().unwrap_or(0), *count, "{topic}");
    }
    assert!(c.get("/recorder/stats").copied().unwrap_or(0) >= 1);

    // Exact channels: schema names, publish_time = stamp_ns, bytes = sample.
    let exact: Vec<&Msg> = msgs
        .iter()
        .filter(|m| m.message_encoding == "apprentice-repr-c")
        .collect();
    // Log times on the wall clock: the recording opens at today's date,
    // its receive times a little after the monotonic stamps (plus the
    // offset).
    let now_wall_ns = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64;
    let day_ns = 86_400_000_000_000u64;
    for m in &exact {
        assert_eq!(m.schema_encoding, "apprentice-layout");
        let stamp_ns: u64 = decode(&m.data);
        assert_eq!(m.publish_time, stamp_ns, "{}", m.topic);
        assert!(
            m.log_time + day_ns > now_wall_ns && m.log_time <= now_wall_ns,
            "{}: log_time {} is not within the last day of the wall clock ({now_wall_ns})",
            m.topic,
            m.log_time
        );
    }
    let states: Vec<JointState> = exact
        .iter()
        .filter(|m| m.topic == "/apprentice/joint_state")
        .map(|m| {
            assert_eq!(m.schema_name, "apprentice::JointState/1");
            assert_eq!(m.data.len(), 224);
            decode(&m.data)
        })
        .collect();
    assert_eq!(states, published_states);
    let models: Vec<u64> = exact
        .iter()
        .filter(|m| m.topic == "/apprentice/task_model")
        .map(|m| decode::<TaskModel>(&m.data).model_id)
        .collect();
    assert_eq!(models, published_models);
    let traces: Vec<IkCycleTrace> = exact
        .iter()
        .filter(|m| m.topic == "/apprentice/trace/ik")
        .map(|m| {
            assert_eq!(m.schema_name, "apprentice::IkCycleTrace/2");
            assert_eq!(m.data.len(), 72);
            decode(&m.data)
        })
        .collect();
    assert_eq!(traces, published_traces);
    let task_traces: Vec<TaskCycleTrace> = exact
        .iter()
        .filter(|m| m.topic == "/apprentice/trace/task")
        .map(|m| {
            assert_eq!(m.schema_name, "apprentice::TaskCycleTrace/3");
            assert_eq!(m.data.len(), 248);
            decode(&m.data)
        })
        .collect();
    assert_eq!(task_traces, published_task_traces);
    let plans: Vec<MpcPlan> = exact
        .iter()
        .filter(|m| m.topic == "/apprentice/mpc_plan")
        .map(|m| {
            assert_eq!(m.schema_name, "apprentice::MpcPlan/1");
            decode(&m.data)
        })
        .collect();
    assert_eq!(plans, published_plans);
    let tracks: Vec<ObstacleTracks> = exact
        .iter()
        .filter(|m| m.topic == "/apprentice/obstacle_tracks")
        .map(|m| {
            assert_eq!(m.schema_name, "apprentice::ObstacleTracks/1");
            assert_eq!(m.data.len(), 3104);
            decode(&m.data)
        })
        .collect();
    assert_eq!(tracks, published_tracks);
    let statuses: Vec<DaemonStatus> = exact
        .iter()
        .filter(|m| m.topic == "/apprentice/status")
        .map(|m| {
            assert_eq!(m.schema_name, "apprentice::DaemonStatus/5");
            assert_eq!(m.data.len(), 648);
            decode(&m.data)
        })
        .collect();
    assert_eq!(statuses.len(), n);
    assert_eq!(statuses[3].perception_frames_late, 3);
    assert_eq!(statuses[3].ssm_speed_scale, 0.5);
    let tracks_layout: serde_json::Value = serde_json::from_slice(
        &exact
            .iter()
            .find(|m| m.topic == "/apprentice/obstacle_tracks")
            .unwrap()
            .schema_data,
    )
    .unwrap();
    assert_eq!(tracks_layout["service"], services::OBSTACLE_TRACKS);
    assert_eq!(
        tracks_layout["structs"]["apprentice::TrackedObstacle/1"]["size_bytes"],
        96
    );
    let grasp: Vec<(
        PosePath,
        GraspTrial,
        GraspOutcome,
        DemoRequest,
        GraspDemonstration,
    )> = (0..n)
        .map(|i| {
            let one = |topic: &str| -> &Msg {
                exact
                    .iter()
                    .filter(|m| m.topic == topic)
                    .nth(i)
                    .copied()
                    .unwrap()
            };
            (
                decode(&one("/apprentice/motion/path").data),
                decode(&one("/apprentice/grasp/trial").data),
                decode(&one("/apprentice/grasp/outcome").data),
                decode(&one("/apprentice/grasp/demo_request").data),
                decode(&one("/apprentice/grasp/demonstration").data),
            )
        })
        .collect();
    // DemoRequest carries a NaN (no successful trial yet): compare bytes.
    for (got, want) in grasp.iter().zip(&published_grasp) {
        assert_eq!(got.0, want.0);
        assert_eq!(got.1, want.1);
        assert_eq!(got.2, want.2);
        assert_eq!(
            apprentice_recorder::layout::bytes_of(&got.3),
            apprentice_recorder::layout::bytes_of(&want.3)
        );
        assert_eq!(got.4, want.4);
    }
    let layout: serde_json::Value = serde_json::from_slice(
        &exact
            .iter()
            .find(|m| m.topic == "/apprentice/camera/top")
            .unwrap()
            .schema_data,
    )
    .unwrap();
    assert_eq!(layout["type_name"], "apprentice::CameraFrameHeader/2");
    assert_eq!(layout["size_bytes"], 136);
    let frames: Vec<&&Msg> = exact
        .iter()
        .filter(|m| m.topic == "/apprentice/camera/top")
        .collect();
    assert_eq!(frames[0].data.len(), 136 + (W * H * 3) as usize);
    assert_eq!(frames[n].data.len(), 136 + (W * H * 3) as usize - 5);

    // JSON views carry the same times as their exact messages.
    for m in msgs
        .iter()
        .filter(|m| m.topic == "/apprentice/joint_state/joints")
    {
        let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        let t = v["timestamp"]["sec"].as_u64().unwrap() * 1_000_000_000
            + v["timestamp"]["nsec"].as_u64().unwrap();
        assert_eq!(t, m.publish_time);
        assert_eq!(v["joints"][6]["name"], "panda_joint7");
    }
    let image: serde_json::Value = serde_json::from_slice(
        &msgs
            .iter()
            .find(|m| m.topic == "/apprentice/camera/top/image")
            .unwrap()
            .data,
    )
    .unwrap();
    assert_eq!(image["encoding"], "rgb8");
    assert_eq!(image["step"], 3 * W);

    // The last statistics message is final and counts the bad frame.
    let last_stats: serde_json::Value = serde_json::from_slice(
        &msgs
            .iter()
            .rev()
            .find(|m| m.topic == "/recorder/stats")
            .unwrap()
            .data,
    )
    .unwrap();
    assert_eq!(last_stats["final"], true);
    let cam_stats = last_stats["services"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["service"] == services::CAMERA_TOP)
        .unwrap();
    assert_eq!(cam_stats["invalid"], 1);
    assert_eq!(cam_stats["written"], N + 1);

    // Metadata and the URDF attachment.
    let mut metadata = BTreeMap::new();
    let mut attachments = Vec::new();
    for r in mcap::read::LinearReader::new(&buf).unwrap() {
        match r.unwrap() {
            mcap::records::Record::Metadata(m) => {
                metadata.insert(m.name.clone(), m.metadata);
            }
            mcap::records::Record::Attachment { header, data, .. } => {
                attachments.push((header.name, header.media_type, data.to_vec()))
            }
            _ => {}
        }
    }
    let recorder = &metadata["apprentice.recorder"];
    assert_eq!(recorder["software_version"], env!("CARGO_PKG_VERSION"));
    assert!(!recorder["git_revision"].is_empty());
    assert_eq!(recorder["bus_prefix"], prefix);
    let offset: i128 = recorder["wall_minus_monotonic_ns"].parse().unwrap();
    // Each log time is a monotonic receive time moved by the offset: back
    // on the monotonic clock it falls inside this test's run.
    let t_end_ns = apprentice_daemon::rt::monotonic_ns() as i128;
    for m in &msgs {
        let received_ns = m.log_time as i128 - offset;
        assert!(
            (t_start_ns as i128..=t_end_ns).contains(&received_ns),
            "{}: log_time {} - offset {offset} = {received_ns} ns is outside the test's run ({t_start_ns}..={t_end_ns})",
            m.topic,
            m.log_time
        );
    }
    assert!(metadata["apprentice.config"]["daemon_config_toml"].contains("[ik_loop]"));
    assert_eq!(metadata["apprentice.seeds"]["world"], "3");
    assert_eq!(
        metadata["apprentice.recorder.stats"]["apprentice/joint_state.written"],
        N.to_string()
    );
    assert_eq!(attachments.len(), 1);
    assert_eq!(attachments[0].0, "panda.urdf");
    assert!(String::from_utf8_lossy(&attachments[0].2).contains("panda_link8"));
}

#[test]
fn only_the_chosen_services_are_recorded_and_duration_ends_the_run() {
    let prefix = unique_prefix("pick");
    let out = temp_mcap("pick");
    let mut rec = start_recorder(
        &prefix,
        &out,
        &["--services", "joint_*", "--duration", "1.5", "--json"],
    );
    let (status, stdout) = wait(&mut rec, Duration::from_secs(30));
    assert!(status.success(), "{status}");
    let summary: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    let services: Vec<&str> = summary["services"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["service"].as_str().unwrap())
        .collect();
    assert_eq!(services, [services::JOINT_STATE, services::JOINT_COMMAND]);
    assert!(
        summary["services"][0]["open"] == false,
        "no publisher: never opened"
    );
    let buf = std::fs::read(&out).unwrap();
    let _ = std::fs::remove_file(&out);
    let file_summary = mcap::Summary::read(&buf).unwrap().unwrap();
    let mut topics: Vec<String> = file_summary
        .channels
        .values()
        .map(|c| c.topic.clone())
        .collect();
    topics.sort();
    assert_eq!(
        topics,
        [
            "/apprentice/joint_command",
            "/apprentice/joint_command/joints",
            "/apprentice/joint_state",
            "/apprentice/joint_state/flange_pose",
            "/apprentice/joint_state/joints",
            "/recorder/stats",
            "/tf",
        ]
    );
}

#[test]
fn bad_arguments_exit_with_code_2_and_say_why() {
    let out = temp_mcap("bad");
    let run = |args: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_apprentice-recorder"))
            .args(args)
            .output()
            .unwrap()
    };
    let o = run(&["-o", out.to_str().unwrap(), "--services", "cameras"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("cameras"));
    let o = run(&["-o", out.to_str().unwrap(), "--seed-info", "nokey"]);
    assert_eq!(o.status.code(), Some(2));
    let o = run(&["-o", out.to_str().unwrap(), "--robot", "kuka"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("kuka"));
    assert!(!out.exists(), "no file is left behind by a refused start");
    // An existing file is not overwritten without --force.
    std::fs::write(&out, b"keep").unwrap();
    let o = run(&["-o", out.to_str().unwrap(), "--duration", "0.1"]);
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(std::fs::read(&out).unwrap(), b"keep");
    let _ = std::fs::remove_file(&out);
}

/// `--camera-view-every N`: every frame on the exact channel (re-execution
/// needs them), the Foxglove image view for every N-th only; 0: none.
#[test]
fn camera_view_every_thins_the_image_view_and_keeps_every_exact_frame() {
    for (every, images) in [(3u32, 3usize), (0, 0)] {
        let prefix = unique_prefix(&format!("camview{every}"));
        let out = temp_mcap(&format!("camview{every}"));
        let mut rec = start_recorder(
            &prefix,
            &out,
            &[
                "--services",
                "camera/top",
                "--camera-view-every",
                &every.to_string(),
                "--retry-ms",
                "50",
            ],
        );
        let config = services::bus_config(Some(&prefix)).unwrap();
        let node = services::node::<ipc::Service>("recorder-camview-test", &config).unwrap();
        let cam_f = services::camera_top(&node).unwrap();
        let frame_len = (H * W * 3) as usize;
        let cam = camera_publisher(&cam_f);
        assert!(wait_for(Duration::from_secs(20), || {
            cam_f.dynamic_config().number_of_subscribers() >= 1
        }));
        const FRAMES: u64 = 7;
        for i in 0..FRAMES {
            let mut frame = cam.loan_slice_uninit(frame_len).unwrap();
            *frame.user_header_mut() = camera_header(i);
            frame
                .write_from_slice(&vec![i as u8; frame_len])
                .send()
                .unwrap();
            std::thread::sleep(Duration::from_millis(20));
        }
        std::thread::sleep(Duration::from_millis(300));
        signal(&rec, libc::SIGTERM);
        let (status, _) = wait(&mut rec, Duration::from_secs(30));
        assert!(status.success(), "{status}");
        let buf = std::fs::read(&out).unwrap();
        let _ = std::fs::remove_file(&out);
        let (msgs, damage) = read_messages(&buf);
        assert!(damage.is_none(), "{damage:?}");
        let c = counts(&msgs);
        assert_eq!(
            c.get("/apprentice/camera/top").copied(),
            Some(FRAMES as usize),
            "{c:?}"
        );
        assert_eq!(
            c.get("/apprentice/camera/top/image").copied().unwrap_or(0),
            images,
            "every {every}: {c:?}"
        );
        assert_eq!(
            c.get("/apprentice/camera/top/calibration").copied(),
            Some(FRAMES as usize),
            "{c:?}"
        );
    }
}
