//! `ik-loop`: the daemon's hard-RT IK cycle against a bare `clock_nanosleep`
//! thread at the same priority, period and CPU.
//!
//! Phases, one after the other (never concurrently), all in one process:
//!
//! 1. baseline, first half: a bare `clock_nanosleep(TIMER_ABSTIME)` thread;
//! 2. the IK loop: the daemon's own cycle (`ik_cycle::run_cycle` through
//!    `threads::BusIkIo`, as `threads::run_ik_thread` runs it: mode
//!    requests -> `IkPorts` receive -> `IkLoop::step` -> send command ->
//!    send trace, each phase timed), fed by an in-process peer thread (its own
//!    iceoryx2 node) that answers commands like a perfect servo (`--peer
//!    clock`, the default: on its own 1 kHz clock, polling, as the
//!    sim-servo; `--peer event`: woken by the command event), publishes a
//!    circular setpoint stream at 50 Hz and reads the cycle traces as a
//!    recorder would;
//! 3. baseline, second half (the halves bracket the IK run, so a VM that
//!    gets noisier or quieter during the run affects both alike);
//! 4. `IkLoop::step` alone, back to back, for the compute percentiles.
//!
//! The counting allocator of the daemon is the global allocator: every
//! counted step must stay off the heap (`step_heap_allocations` = 0).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use apprentice_bench::{
    Figures, LatencyRecorder, Out, goal, lock_memory, nproc, ratio, setup_rt_thread,
};
use apprentice_daemon::bus::{self, BusConfig, IkPorts};
use apprentice_daemon::config::DaemonConfig;
use apprentice_daemon::ik_cycle::{IkPhase, run_cycle};
use apprentice_daemon::ik_loop::{IkLoop, IkLoopConfig};
use apprentice_daemon::robot::{JointVector, RobotModel, pose_to_arrays};
use apprentice_daemon::rt::alloc_counter::{
    CountingAllocator, claim_rt_pool, count_allocations_in, last_step_heap_allocation,
    step_heap_allocations, step_pool_allocations,
};
use apprentice_daemon::rt::{PeriodicClock, monotonic_ns, sleep_until_ns};
use apprentice_daemon::safety::ModeRequest;
use apprentice_daemon::threads::{BusIkIo, Shared};
use clap::Parser;
use iceoryx2::prelude::*;
use nalgebra::Isometry3;
use shm_schemas::services;
use shm_schemas::{
    DaemonMode, JointState, ObstacleTracks, TaskSetpoint, TrackedObstacle, setpoint_flags,
};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

/// The Panda's ready pose, rad.
const Q_READY: [f64; 7] = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785];
/// Radius of the circular target, m.
const CIRCLE_RADIUS_M: f64 = 0.05;
/// Angular rate of the circular target, rad/s (one turn in ~6.3 s).
const CIRCLE_RATE_RAD_S: f64 = 1.0;
/// Setpoint stream rate, Hz (the daemon's task loop).
const SETPOINT_RATE_HZ: f64 = 50.0;

/// The IK cycle at its real rate beside a bare clock_nanosleep thread, plus
/// the compute time of `IkLoop::step` back to back.
#[derive(Debug, Parser)]
#[command(name = "ik-loop")]
struct Args {
    /// Print only the final JSON line.
    #[arg(long)]
    json: bool,
    /// IK cycles at `--rate-hz`.
    #[arg(long, default_value_t = 10_000)]
    cycles: u64,
    /// IK rate, Hz.
    #[arg(long, default_value_t = 250.0, value_parser = apprentice_daemon::numeric::finite)]
    rate_hz: f64,
    /// Cycles of the bare clock_nanosleep baseline (half before, half after
    /// the IK loop).
    #[arg(long, default_value_t = 2_500)]
    baseline_cycles: u64,
    /// Back-to-back `IkLoop::step` calls for the compute percentiles.
    #[arg(long, default_value_t = 100_000)]
    compute_steps: u64,
    /// SCHED_FIFO priority of the IK and baseline threads.
    #[arg(long, default_value_t = 80, value_parser = clap::value_parser!(i32).range(1..=99))]
    fifo_priority: i32,
    /// Run without SCHED_FIFO.
    #[arg(long)]
    no_fifo: bool,
    /// CPU of the IK and baseline threads (the peer runs on the others).
    #[arg(long, default_value_t = 1)]
    cpu: usize,
    /// Built-in robot.
    #[arg(long, default_value = "panda")]
    robot: String,
    /// The servo stand-in: `clock` (as apprentice-sim-servo and a hardware
    /// driver: its own 1 kHz clock, polling the commands, a state every
    /// 4 ms; no listener on the command event) or `event` (woken by the
    /// command event, answering each command at once).
    #[arg(long, value_enum, default_value_t = PeerMode::Clock)]
    peer: PeerMode,
}

/// One timed cycle, recorded into a preallocated buffer by the RT thread.
#[derive(Debug, Clone, Copy, Default)]
struct CycleRecord {
    lateness_ns: u64,
    compute_ns: u64,
    /// Receive, step, send, trace parts of `compute_ns`, ns.
    rx_ns: u64,
    step_ns: u64,
    tx_ns: u64,
    trace_ns: u64,
    skipped: u64,
    overrun: bool,
}

#[derive(Debug, Default)]
struct LoopResult {
    fifo: bool,
    pinned: bool,
    refused: Vec<String>,
    cycles: Vec<CycleRecord>,
    heap_allocations: u64,
    heap_allocation_cycles: Vec<u64>,
    pool_allocations: u64,
    tracking_cycles: u64,
    resumes: u64,
    final_mode: Option<DaemonMode>,
    step_compute: Vec<u64>,
    /// The same steps with the separation monitor fed 8 tracked obstacles.
    step_ssm_compute: Vec<u64>,
    ssm_scaled_steps: u64,
    step_heap_allocations: u64,
}

fn period_ns(rate_hz: f64) -> u64 {
    (1e9 / rate_hz).round() as u64
}

fn rt_priority(args: &Args) -> Option<i32> {
    (!args.no_fifo).then_some(args.fifo_priority)
}

/// A bare periodic `clock_nanosleep` thread: the scheduler's and the VM's
/// wake-up latency with nothing else in the cycle.
fn baseline(args: &Args, cycles: u64) -> (Vec<u64>, bool) {
    let (priority, cpu, period) = (rt_priority(args), args.cpu, period_ns(args.rate_hz));
    std::thread::Builder::new()
        .name("bench-baseline".into())
        .spawn(move || {
            let rt = setup_rt_thread(priority, Some(cpu));
            let mut lateness = Vec::with_capacity(cycles as usize);
            let mut deadline = monotonic_ns() + period;
            for _ in 0..cycles {
                sleep_until_ns(deadline);
                let woke = monotonic_ns();
                lateness.push(woke.saturating_sub(deadline));
                deadline += period;
                // Same policy as PeriodicClock: skip missed deadlines.
                if woke >= deadline + period {
                    deadline += (woke - deadline) / period * period;
                }
            }
            (lateness, rt.fifo)
        })
        .expect("spawning the baseline thread")
        .join()
        .expect("baseline thread panicked")
}

fn circle_setpoint(home: &Isometry3<f64>, t_s: f64, seq: u64, now_ns: u64) -> TaskSetpoint {
    let (s, c) = (t_s * CIRCLE_RATE_RAD_S).sin_cos();
    let mut pose = *home;
    pose.translation.vector.y += CIRCLE_RADIUS_M * s;
    pose.translation.vector.z += CIRCLE_RADIUS_M * (c - 1.0);
    let (p, q) = pose_to_arrays(&pose);
    let w = CIRCLE_RADIUS_M * CIRCLE_RATE_RAD_S;
    let mut sp = TaskSetpoint {
        stamp_ns: now_ns,
        seq,
        motion_id: 1,
        valid_for_ns: (2.0e9 / SETPOINT_RATE_HZ) as u64,
        base_p_ee_m: p,
        base_quat_ee_xyzw: q,
        base_v_ee_m_s: [0.0, w * c, -w * s],
        joint_count: Q_READY.len() as u32,
        flags: setpoint_flags::POSTURE_VALID,
        ..TaskSetpoint::default()
    };
    sp.q_posture_rad[..Q_READY.len()].copy_from_slice(&Q_READY);
    sp
}

fn ready_state() -> JointState {
    let mut s = JointState {
        joint_count: Q_READY.len() as u32,
        ..JointState::default()
    };
    s.q_rad[..Q_READY.len()].copy_from_slice(&Q_READY);
    s
}

/// The peer's joint-state period, ns (the sim-servo's 250 Hz).
const STATE_PERIOD_NS: u64 = 4_000_000;

/// The servo's clock period in `PeerMode::Clock`, ns (the sim-servo's 1 kHz).
const SERVO_TICK_NS: u64 = 1_000_000;

/// How the servo stand-in learns of a command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum PeerMode {
    /// Its own 1 kHz clock, polling (apprentice-sim-servo, a hardware driver).
    Clock,
    /// Woken by the command event.
    Event,
}

impl PeerMode {
    fn name(self) -> &'static str {
        match self {
            Self::Clock => "clock",
            Self::Event => "event",
        }
    }
}

/// The servo and task loop stand-in: a perfect servo (the joint state at
/// the commanded position) and the circular setpoint stream at 50 Hz. With
/// `PeerMode::Event` it sleeps on the command event and answers each
/// command at once; with `PeerMode::Clock` it runs on its own 1 kHz
/// absolute clock as the sim-servo does, takes the commands that arrived
/// and publishes a state every 4 ms, and has no listener, so the IK
/// cycle's notify wakes nobody.
fn peer(
    config: &BusConfig,
    home: Isometry3<f64>,
    mode: PeerMode,
    stop: &AtomicBool,
    ready: &AtomicBool,
) -> Result<(), String> {
    let e = |what: &'static str| move |err: services::OpenError| format!("{what}: {err}");
    let node = services::node::<ipc::Service>("bench-ik-peer", config).map_err(e("node"))?;
    let state_pub = services::joint_state(&node)
        .map_err(e("joint_state"))?
        .publisher_builder()
        .create()
        .map_err(|err| format!("joint_state publisher: {err:?}"))?;
    let sp_pub = services::task_setpoint(&node)
        .map_err(e("task_setpoint"))?
        .publisher_builder()
        .create()
        .map_err(|err| format!("task_setpoint publisher: {err:?}"))?;
    let cmd_sub = services::joint_command(&node)
        .map_err(e("joint_command"))?
        .subscriber_builder()
        .create()
        .map_err(|err| format!("joint_command subscriber: {err:?}"))?;
    let cmd_listener = match mode {
        PeerMode::Event => Some(
            services::listener(
                &services::joint_command_event(&node).map_err(e("joint_command_event"))?,
                services::JOINT_COMMAND_EVENT,
            )
            .map_err(e("listener"))?,
        ),
        PeerMode::Clock => None,
    };
    let mut clock = PeriodicClock::new(SERVO_TICK_NS);
    // A reader of the cycle traces, as a recorder is (the trace's cost is
    // measured with one subscriber to deliver to).
    let trace_sub = services::trace_ik(&node)
        .map_err(e("trace_ik"))?
        .subscriber_builder()
        .create()
        .map_err(|err| format!("trace subscriber: {err:?}"))?;
    let mut state = ready_state();
    let sp_period_ns = period_ns(SETPOINT_RATE_HZ);
    let t0 = monotonic_ns();
    let mut next_sp_ns = t0;
    let mut sp_seq = 0u64;
    // SYNC: Release pairs with the Acquire in the IK thread: ports are open.
    ready.store(true, Ordering::Release);
    // SYNC: Relaxed: a stop flag, no data published with it.
    while !stop.load(Ordering::Relaxed) {
        let now = monotonic_ns();
        if now >= next_sp_ns {
            sp_seq += 1;
            let sp = circle_setpoint(&home, (now - t0) as f64 * 1e-9, sp_seq, now);
            let _ = sp_pub.send_copy(sp);
            next_sp_ns += sp_period_ns;
            if next_sp_ns <= now {
                next_sp_ns = now + sp_period_ns;
            }
        }
        while let Ok(Some(_)) = trace_sub.receive() {}
        let mut got = false;
        while let Ok(Some(c)) = cmd_sub.receive() {
            state.q_rad = c.q_rad;
            state.last_command_seq = c.seq;
            got = true;
        }
        // Event: answer each command at once; without commands (the IK
        // loop sends none until it has a joint state) keep publishing at
        // the servo's rate, as the sim-servo does. Clock: the servo's rate
        // only.
        let now = monotonic_ns();
        let answer = got && mode == PeerMode::Event;
        if answer || now.saturating_sub(state.stamp_ns) >= STATE_PERIOD_NS {
            state.seq += 1;
            state.stamp_ns = now;
            let _ = state_pub.send_copy(state);
        }
        match &cmd_listener {
            Some(listener) => {
                let wait_ns = next_sp_ns
                    .min(state.stamp_ns + STATE_PERIOD_NS)
                    .saturating_sub(monotonic_ns())
                    .max(100_000);
                let _ = listener.timed_wait(|_| {}, Duration::from_nanos(wait_ns));
            }
            None => {
                clock.wait();
            }
        }
    }
    Ok(())
}

/// Eight columns around the flange's home, at rest but for one that
/// walks back and forth past it at 1 m/s (a 4 s period).
fn bench_tracks(home: &Isometry3<f64>, now_ns: u64, seq: u64) -> ObstacleTracks {
    let mut t = ObstacleTracks {
        stamp_ns: now_ns,
        seq,
        source_frame_stamp_ns: now_ns,
        count: 8,
        ..ObstacleTracks::default()
    };
    let c = home.translation.vector;
    let phase = (now_ns as f64 * 1e-9 * std::f64::consts::FRAC_PI_2).sin();
    for (i, o) in t.tracks.iter_mut().take(8).enumerate() {
        let a = i as f64 * std::f64::consts::FRAC_PI_4;
        let (mut x, y) = (c.x + 0.6 * a.cos(), c.y + 0.6 * a.sin());
        let mut vx = 0.0;
        if i == 0 {
            x = c.x + 0.25 + 0.3 * phase;
            vx = 1.0;
        }
        *o = TrackedObstacle {
            base_p_m: [x, y, 0.0],
            base_v_m_s: [vx, 0.0, 0.0],
            position_sigma_m: 0.005,
            velocity_sigma_m_s: 0.05,
            radius_m: 0.05,
            height_m: 1.0,
            measured_stamp_ns: now_ns,
            id: i as u32 + 1,
            class_id: 0,
        };
    }
    t
}

fn loop_config(rate_hz: f64) -> IkLoopConfig {
    let mut config = DaemonConfig::embedded();
    config.ik_loop.rate_hz = rate_hz;
    IkLoopConfig::from_daemon_config(&config)
}

/// The IK thread: the timed loop, then the back-to-back step phase.
fn ik_thread(
    args: &Args,
    model: &RobotModel,
    config: &BusConfig,
    peer_ready: &AtomicBool,
) -> Result<LoopResult, String> {
    let rt = setup_rt_thread(rt_priority(args), Some(args.cpu));
    let mut r = LoopResult {
        fifo: rt.fifo,
        pinned: rt.pinned,
        refused: rt.refused,
        ..LoopResult::default()
    };
    if !claim_rt_pool() {
        return Err("the RT allocation pool is already claimed".into());
    }
    let ports = IkPorts::open(config).map_err(|e| e.to_string())?;
    let period = period_ns(args.rate_hz);
    let mut ik_loop = IkLoop::new(model, &loop_config(args.rate_hz)).map_err(|e| e.to_string())?;
    let t_wait = monotonic_ns();
    // SYNC: Acquire pairs with the peer's Release: its ports exist.
    while !peer_ready.load(Ordering::Acquire) {
        if monotonic_ns() - t_wait > 5_000_000_000 {
            return Err("the peer thread did not start within 5 s".into());
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    r.cycles = Vec::with_capacity(args.cycles as usize);
    let heap0 = step_heap_allocations();
    let pool0 = step_pool_allocations();
    let mut clock = PeriodicClock::new(period);
    // The daemon's bus adapter and hand-off queues, timing each phase.
    let shared = Shared::new();
    let mut io = BusIkIo::new(&ports, &shared);
    io.phase_start_ns = Some([0; IkPhase::COUNT]);
    let mut heap_seen = heap0;
    r.heap_allocation_cycles = Vec::with_capacity(16);
    for k in 0..args.cycles {
        let tick = clock.wait();
        let t0 = monotonic_ns();
        if ports.maintain_connections().is_err() {
            io.io_faults += 1;
        }
        // The daemon's service thread would forward a client's resume;
        // here the bench resumes after a stale-state hold itself (through
        // the same queue) so the workload stays "tracking".
        let resumed = ik_loop.mode() == DaemonMode::Hold
            && shared.push_mode_request(k + 1, ModeRequest::Resume);
        let mode =
            count_allocations_in(|| run_cycle(&mut ik_loop, &mut io, tick.woke_ns, k + 1).mode);
        while shared.pop_mode_reply().is_some() {}
        let phase = io.phase_start_ns.unwrap_or_default();
        let (ta, tb, tc) = (
            phase[IkPhase::Solve as usize],
            phase[IkPhase::SendCommand as usize],
            phase[IkPhase::Trace as usize],
        );
        let t1 = monotonic_ns();
        let heap_now = step_heap_allocations();
        if heap_now != heap_seen && r.heap_allocation_cycles.len() < 16 {
            r.heap_allocation_cycles.push(k);
        }
        heap_seen = heap_now;
        r.resumes += u64::from(resumed);
        if mode == DaemonMode::Tracking {
            r.tracking_cycles += 1;
        }
        // Capacity reserved above: no allocation.
        r.cycles.push(CycleRecord {
            lateness_ns: tick.lateness_ns(),
            compute_ns: t1 - t0,
            rx_ns: ta - t0,
            step_ns: tb - ta,
            tx_ns: tc - tb,
            trace_ns: t1 - tc,
            skipped: tick.skipped,
            overrun: t1 > tick.deadline_ns + period,
        });
    }
    r.final_mode = Some(ik_loop.mode());
    r.heap_allocations = step_heap_allocations() - heap0;
    r.pool_allocations = step_pool_allocations() - pool0;
    if io.io_faults > 0 {
        r.refused
            .push(format!("{} bus faults in the timed loop", io.io_faults));
    }

    // Back to back, no bus: `IkLoop::step` alone, on simulated time, with a
    // perfect servo and the 50 Hz circle, on the same RT thread (no tracks:
    // the monitor is idle); then again with the separation monitor at
    // work: 8 tracked columns, one walking past the flange so the speed is
    // scaled part of the time.
    let heap0 = step_heap_allocations();
    let mut ik_loop = IkLoop::new(model, &loop_config(args.rate_hz)).map_err(|e| e.to_string())?;
    r.step_compute = back_to_back(&mut ik_loop, model, args, false);
    let mut ik_ssm = IkLoop::new(model, &loop_config(args.rate_hz)).map_err(|e| e.to_string())?;
    r.step_ssm_compute = back_to_back(&mut ik_ssm, model, args, true);
    r.ssm_scaled_steps =
        ik_ssm.separation_monitor().scaled_cycles + ik_ssm.separation_monitor().stop_cycles;
    r.step_heap_allocations = step_heap_allocations() - heap0;
    if ik_loop.mode() != DaemonMode::Tracking {
        r.refused.push(format!(
            "back-to-back phase ended in mode {:?}, not tracking",
            ik_loop.mode()
        ));
    }
    Ok(r)
}

/// `compute_steps` IK steps back to back on simulated time (a perfect servo,
/// the 50 Hz circle; with `tracks`, 8 tracked columns each setpoint
/// period); the compute time of each, ns.
fn back_to_back(ik: &mut IkLoop, model: &RobotModel, args: &Args, tracks: bool) -> Vec<u64> {
    let period = period_ns(args.rate_hz);
    let home = model.fk(&JointVector::from_column_slice(&ready_state().q_rad));
    let mut state = ready_state();
    let sp_every = (args.rate_hz / SETPOINT_RATE_HZ).round().max(1.0) as u64;
    let mut compute = Vec::with_capacity(args.compute_steps as usize);
    for k in 0..args.compute_steps {
        let now = 1 + k * period;
        state.seq = k + 1;
        state.stamp_ns = now;
        let sp = k
            .is_multiple_of(sp_every)
            .then(|| circle_setpoint(&home, now as f64 * 1e-9, k / sp_every + 1, now));
        if tracks && k.is_multiple_of(sp_every) {
            ik.on_tracks(&bench_tracks(&home, now, k / sp_every + 1), now);
        }
        let t0 = monotonic_ns();
        let cmd = count_allocations_in(|| ik.step(now, Some(&state), sp.as_ref()).0.copied());
        let t1 = monotonic_ns();
        // Every step here has a joint state, so there is always a command.
        if let Some(cmd) = cmd {
            state.q_rad = cmd.q_rad;
        }
        compute.push(t1 - t0);
    }
    compute
}

fn summarize(values: impl IntoIterator<Item = u64>) -> apprentice_bench::Summary {
    let mut rec = LatencyRecorder::new();
    for v in values {
        rec.record_ns(v);
    }
    rec.summary()
}

fn main() {
    let args = Args::parse();
    if let Err(e) = run(&args) {
        eprintln!("ik-loop: {e}");
        std::process::exit(1);
    }
}

fn run(args: &Args) -> Result<(), String> {
    let out = Out {
        json_only: args.json,
    };
    if !(1.0..=10_000.0).contains(&args.rate_hz) {
        return Err(format!("--rate-hz {} is outside 1..=10000", args.rate_hz));
    }
    if args.cpu >= nproc() {
        return Err(format!(
            "--cpu {} does not exist ({} CPUs)",
            args.cpu,
            nproc()
        ));
    }
    let locked = lock_memory();
    if let Err(e) = &locked {
        eprintln!("ik-loop: WARNING: {e}");
    }
    let model = RobotModel::builtin(&args.robot).map_err(|e| e.to_string())?;
    if model.joint_count() != Q_READY.len() {
        return Err(format!(
            "robot '{}' has {} joints; the bench's ready pose is for the 7-joint Panda",
            args.robot,
            model.joint_count()
        ));
    }
    let period = period_ns(args.rate_hz);
    out.say(format!(
        "ik-loop: {} cycles at {} Hz on CPU {}, SCHED_FIFO {}; baseline {} cycles (half before, half after); {} back-to-back steps",
        args.cycles,
        args.rate_hz,
        args.cpu,
        rt_priority(args).map_or("off".to_owned(), |p| p.to_string()),
        args.baseline_cycles,
        args.compute_steps
    ));

    let first = args.baseline_cycles / 2;
    let (mut base, base_fifo_a) = baseline(args, first);

    let prefix = format!("bench_ik_{}_", std::process::id());
    let config = bus::config(Some(&prefix)).map_err(|e| e.to_string())?;
    let home = model.fk(&JointVector::from_column_slice(&ready_state().q_rad));
    let stop = Arc::new(AtomicBool::new(false));
    let peer_ready = Arc::new(AtomicBool::new(false));
    let peer_cpu = (0..nproc()).find(|&c| c != args.cpu);
    let peer_mode = args.peer;
    let peer_handle = {
        let (config, stop, ready) = (config.clone(), stop.clone(), peer_ready.clone());
        let priority = rt_priority(args).map(|p| (p - 10).max(1));
        std::thread::Builder::new()
            .name("bench-ik-peer".into())
            .spawn(move || {
                let _ = setup_rt_thread(priority, peer_cpu);
                let r = peer(&config, home, peer_mode, &stop, &ready);
                // SYNC: Relaxed: wakes nobody; the IK thread times out on its own.
                ready.store(true, Ordering::Relaxed);
                r
            })
            .map_err(|e| e.to_string())?
    };
    let ik = std::thread::scope(|s| {
        let h = std::thread::Builder::new()
            .name("bench-ik".into())
            .spawn_scoped(s, || ik_thread(args, &model, &config, &peer_ready))
            .map_err(|e| e.to_string())?;
        h.join().map_err(|_| "IK thread panicked".to_owned())?
    });
    // SYNC: Relaxed: see the peer loop.
    stop.store(true, Ordering::Relaxed);
    let peer_result = peer_handle
        .join()
        .map_err(|_| "peer thread panicked".to_owned())?;
    let ik = ik?;
    peer_result?;

    let (base_b, base_fifo_b) = baseline(args, args.baseline_cycles - first);
    base.extend(base_b);

    for r in &ik.refused {
        eprintln!("ik-loop: WARNING: {r}");
    }
    let lateness = summarize(ik.cycles.iter().map(|c| c.lateness_ns));
    let compute = summarize(ik.cycles.iter().map(|c| c.compute_ns));
    let rx = summarize(ik.cycles.iter().map(|c| c.rx_ns));
    let step_in_loop = summarize(ik.cycles.iter().map(|c| c.step_ns));
    let tx = summarize(ik.cycles.iter().map(|c| c.tx_ns));
    let trace = summarize(ik.cycles.iter().map(|c| c.trace_ns));
    let base_lateness = summarize(base.iter().copied());
    let step = summarize(ik.step_compute.iter().copied());
    let overruns = ik.cycles.iter().filter(|c| c.overrun).count() as u64;
    let skipped: u64 = ik.cycles.iter().map(|c| c.skipped).sum();
    let ratio_p99 = ratio(lateness.p99_ns, base_lateness.p99_ns);

    out.say(format!(
        "IK thread: SCHED_FIFO {}, pinned {}, memory locked {}",
        ik.fifo,
        ik.pinned,
        locked.is_ok()
    ));
    out.say(lateness.line("IK wake-up lateness"));
    out.say(base_lateness.line("bare nanosleep lateness"));
    out.say(compute.line("IK cycle compute (w/ bus)"));
    out.say(rx.line("  of which receive"));
    out.say(step_in_loop.line("  of which IkLoop::step"));
    out.say(tx.line("  of which send + notify"));
    out.say(trace.line("  of which the cycle trace"));
    out.say(step.line("IkLoop::step back-to-back"));
    out.say(format!(
        "overruns {overruns}, skipped {skipped}, tracking {}/{} cycles, resumes after stale holds {}, final mode {:?}",
        ik.tracking_cycles, args.cycles, ik.resumes, ik.final_mode
    ));
    out.say(format!(
        "heap allocations in steps: timed loop {} (in cycles {:?}), back-to-back {} (pool: {})",
        ik.heap_allocations,
        ik.heap_allocation_cycles,
        ik.step_heap_allocations,
        ik.pool_allocations
    ));
    out.say(format!(
        "lateness p99 IK / baseline: {ratio_p99:?}; IkLoop::step p99.9 {:.3} us (target <= 50 us)",
        step.p999_ns as f64 / 1e3
    ));

    let mut f = Figures::new("ik-loop");
    f.set("robot", args.robot.clone());
    f.set("cycles", args.cycles);
    f.set("rate_hz", args.rate_hz);
    f.set("period_ns", period);
    f.set("cpu", args.cpu as u64);
    f.set("peer", args.peer.name());
    f.set("fifo", ik.fifo);
    f.set("fifo_priority", rt_priority(args).unwrap_or(0));
    f.set("baseline_fifo", base_fifo_a && base_fifo_b);
    f.set("pinned", ik.pinned);
    f.set("memory_locked", locked.is_ok());
    f.set("baseline_order", "half before and half after the IK loop");
    f.latency("ik_lateness", &lateness);
    f.latency("ik_cycle_compute", &compute);
    f.latency("baseline_lateness", &base_lateness);
    f.set("ratio_ik_to_baseline_lateness_p99", ratio_p99);
    f.latency("ik_cycle_receive", &rx);
    f.latency("ik_cycle_step", &step_in_loop);
    f.latency("ik_cycle_send", &tx);
    f.latency("ik_cycle_trace", &trace);
    f.latency("ik_step_compute", &step);
    let step_ssm = summarize(ik.step_ssm_compute.iter().copied());
    f.latency("ik_step_ssm_compute", &step_ssm);
    f.set(
        "ratio_ssm_step_to_step_p50",
        step_ssm.p50_ns as f64 / step.p50_ns.max(1) as f64,
    );
    // What the monitor adds to a step (two FKs and 8 tracks).
    f.set(
        "ssm_step_cost_p50_us",
        (step_ssm.p50_ns as f64 - step.p50_ns as f64) * 1e-3,
    );
    f.set("ssm_limited_steps", ik.ssm_scaled_steps);
    f.set("overruns", overruns);
    f.set("skipped_cycles", skipped);
    f.set("tracking_cycles", ik.tracking_cycles);
    f.set("stale_hold_resumes", ik.resumes);
    f.set(
        "step_heap_allocations",
        ik.heap_allocations + ik.step_heap_allocations,
    );
    f.set(
        "step_heap_allocation_cycles",
        ik.heap_allocation_cycles.clone(),
    );
    let (phase, bytes) = last_step_heap_allocation().unwrap_or((0, 0));
    f.set(
        "step_heap_allocation_last",
        format!("{} ({bytes} B)", IkPhase::name_of(phase)),
    );
    f.set("step_pool_allocations", ik.pool_allocations);
    // The goals of docs/BENCHMARKS.md (issue 20).
    f.set(
        "goal_ik_cycle_compute_p999_le_100us",
        goal(compute.p999_ns <= 100_000),
    );
    f.set(
        "goal_step_heap_allocations_zero",
        goal(ik.heap_allocations + ik.step_heap_allocations == 0),
    );
    f.host();
    out.finish(&f);
    Ok(())
}
