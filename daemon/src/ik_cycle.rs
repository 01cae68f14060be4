//! One hard-RT IK cycle, whole: mode requests -> newest joint state and
//! setpoint -> [`IkLoop::step`] -> joint command -> cycle trace.
//!
//! [`run_cycle`] is the only copy of the cycle. Its inputs and outputs go
//! through [`IkIo`]: the daemon's IK thread serves them from the bus
//! ([`crate::threads::BusIkIo`]), the `ik-loop` bench and the allocation
//! tests use that same bus adapter, [`crate::lockstep`] serves a simulated
//! servo and a re-execution serves a recording. So the zero-allocation test
//! and the bench measure the code that ships.
//!
//! Pure: no bus and no OS here.

use shm_schemas::{
    ErrorCode, IkCycleTrace, JointCommand, JointState, ObstacleTracks, TaskSetpoint, trace_flags,
};

use crate::ik_loop::{CycleReport, IkLoop};
use crate::safety::ModeRequest;

/// What an IK cycle is doing: [`IkIo::enter`] is called as each begins
/// (the daemon attributes a heap allocation to it, the bench times it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum IkPhase {
    /// Outside the named phases.
    Other = 0,
    /// Mode requests from the service thread.
    Requests = 1,
    /// Receiving joint state.
    ReceiveJointState = 2,
    /// Receiving task setpoints.
    ReceiveSetpoint = 3,
    /// Safety checks, hold and IK (`IkLoop::step`).
    Solve = 4,
    /// Loaning and sending the joint command.
    SendCommand = 5,
    /// Notifying the joint-command event.
    NotifyCommand = 6,
    /// Publishing the cycle sample to the service thread.
    Report = 7,
    /// Publishing the cycle trace.
    Trace = 8,
    /// Receiving obstacle tracks (the separation monitor's input).
    ReceiveTracks = 9,
}

impl IkPhase {
    /// Number of phases (the largest code + 1).
    pub const COUNT: usize = 10;

    /// Lower-case name for logs.
    pub fn name_of(code: u8) -> &'static str {
        match code {
            1 => "mode requests",
            2 => "receive joint state",
            3 => "receive setpoint",
            4 => "solve",
            5 => "send command",
            6 => "notify command",
            7 => "report",
            8 => "trace",
            9 => "receive tracks",
            _ => "other",
        }
    }
}

/// The inputs and effects of one IK cycle.
///
/// # Real-time
/// Every method runs inside the hard-RT step: no allocation, no lock, no
/// blocking call.
pub trait IkIo {
    /// The cycle enters `phase`.
    fn enter(&mut self, phase: IkPhase);
    /// Hands each pending mode request to `apply`, oldest first, and
    /// passes its result back to whoever asked.
    fn serve_mode_requests(&mut self, apply: impl FnMut(ModeRequest) -> Result<(), ErrorCode>);
    /// The newest joint state received since the last cycle.
    fn newest_joint_state(&mut self) -> Option<JointState>;
    /// The newest task setpoint received since the last cycle.
    fn newest_setpoint(&mut self) -> Option<TaskSetpoint>;
    /// Hands the newest obstacle tracks received since the last cycle to
    /// `f` (in place: the sample is 3 KiB).
    fn with_newest_tracks(&mut self, f: impl FnOnce(&ObstacleTracks));
    /// Sends the cycle's joint command (and wakes the servo).
    fn send_command(&mut self, command: &JointCommand);
    /// Publishes what the cycle consumed.
    fn send_trace(&mut self, trace: &IkCycleTrace);
}

/// One IK cycle at `now_ns`, the `cycle`-th since start: serves the mode
/// requests at the cycle boundary, steps `ik` on the newest samples, sends
/// its command (none while `Starting`) and the cycle's trace.
///
/// # Real-time
/// No allocation, no lock, no formatting (tests/ik_cycle_alloc.rs counts
/// it over the bus).
pub fn run_cycle(ik: &mut IkLoop, io: &mut impl IkIo, now_ns: u64, cycle: u64) -> CycleReport {
    // What the step consumes, for re-execution (shm_schemas::trace).
    let mut trace = IkCycleTrace {
        stamp_ns: now_ns,
        seq: cycle,
        ..IkCycleTrace::default()
    };
    io.enter(IkPhase::Requests);
    io.serve_mode_requests(|request| {
        trace_mode_request(&mut trace, request);
        ik.request(request)
    });
    io.enter(IkPhase::ReceiveJointState);
    let state = io.newest_joint_state();
    io.enter(IkPhase::ReceiveSetpoint);
    let setpoint = io.newest_setpoint();
    io.enter(IkPhase::ReceiveTracks);
    io.with_newest_tracks(|tracks| {
        trace.tracks_seq = tracks.seq;
        trace.flags |= trace_flags::HAS_TRACKS;
        ik.on_tracks(tracks, now_ns);
    });
    io.enter(IkPhase::Solve);
    let (command, report) = ik.step(now_ns, state.as_ref(), setpoint.as_ref());
    trace_step(&mut trace, state.as_ref(), setpoint.as_ref(), command);
    io.enter(IkPhase::SendCommand);
    if let Some(command) = command {
        io.send_command(command);
    }
    io.enter(IkPhase::Trace);
    io.send_trace(&trace);
    io.enter(IkPhase::Other);
    report
}

/// Adds a mode request to the cycle's trace (more than the trace holds
/// marks it incomplete: such a cycle cannot be re-executed).
///
/// # Real-time
/// No allocation.
fn trace_mode_request(trace: &mut IkCycleTrace, request: ModeRequest) {
    let i = trace.mode_request_count as usize;
    if i < trace.mode_requests.len() {
        trace.mode_requests[i] = request.trace_code();
        trace.mode_request_count += 1;
    } else {
        trace.flags |= trace_flags::INCOMPLETE;
    }
}

/// Names in the cycle's trace the samples handed to `IkLoop::step` and the
/// command it returned.
///
/// # Real-time
/// No allocation.
fn trace_step(
    trace: &mut IkCycleTrace,
    state: Option<&JointState>,
    setpoint: Option<&TaskSetpoint>,
    command: Option<&JointCommand>,
) {
    if let Some(s) = state {
        trace.joint_state_seq = s.seq;
        trace.flags |= trace_flags::HAS_JOINT_STATE;
    }
    if let Some(s) = setpoint {
        trace.setpoint_seq = s.seq;
        trace.flags |= trace_flags::HAS_SETPOINT;
    }
    if let Some(c) = command {
        trace.output_seq = c.seq;
        trace.flags |= trace_flags::HAS_OUTPUT;
    }
}

/// Counts the faults the IK loop reports into the word the task loop
/// reads (`count << 8 | ErrorCode` of the newest): a motion that saw one
/// fails with that code even if the hold it caused was too brief for the
/// task loop to observe.
#[derive(Debug, Clone, Copy, Default)]
pub struct FaultWord {
    count: u64,
    word: u64,
}

impl FaultWord {
    /// Takes in a cycle's report; returns the new word if a fault began.
    pub fn record(&mut self, report: &CycleReport) -> Option<u64> {
        let code = report.fault?;
        self.count += 1;
        self.word = (self.count << 8) | code as u64;
        Some(self.word)
    }

    /// The newest word (0 before the first fault).
    pub fn word(&self) -> u64 {
        self.word
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ik::IkConfig;
    use crate::ik_loop::IkLoopConfig;
    use crate::robot::{PANDA_READY_RAD, RobotModel};
    use shm_schemas::DaemonMode;

    /// A scripted cycle's inputs, and what it sent.
    #[derive(Default)]
    struct Script {
        requests: Vec<(ModeRequest, Option<Result<(), ErrorCode>>)>,
        state: Option<JointState>,
        phases: Vec<IkPhase>,
        commands: Vec<JointCommand>,
        traces: Vec<IkCycleTrace>,
    }

    impl IkIo for Script {
        fn enter(&mut self, phase: IkPhase) {
            self.phases.push(phase);
        }
        fn serve_mode_requests(
            &mut self,
            mut apply: impl FnMut(ModeRequest) -> Result<(), ErrorCode>,
        ) {
            for (r, result) in &mut self.requests {
                if result.is_none() {
                    *result = Some(apply(*r));
                }
            }
        }
        fn newest_joint_state(&mut self) -> Option<JointState> {
            self.state.take()
        }
        fn newest_setpoint(&mut self) -> Option<TaskSetpoint> {
            None
        }
        fn with_newest_tracks(&mut self, _f: impl FnOnce(&ObstacleTracks)) {}
        fn send_command(&mut self, command: &JointCommand) {
            self.commands.push(*command);
        }
        fn send_trace(&mut self, trace: &IkCycleTrace) {
            self.traces.push(*trace);
        }
    }

    #[test]
    fn a_cycle_applies_requests_first_and_traces_what_it_consumed_and_sent() {
        let model = RobotModel::builtin("panda").unwrap();
        let mut ik = IkLoop::new(
            &model,
            &IkLoopConfig::with_defaults(0.004, 3, IkConfig::default()),
        )
        .unwrap();
        let mut io = Script::default();
        // Starting: nothing to command, the trace says so.
        let r = run_cycle(&mut ik, &mut io, 4_000_000, 1);
        assert_eq!(r.mode, DaemonMode::Starting);
        assert!(io.commands.is_empty());
        assert_eq!(io.traces[0].flags, 0);
        let mut state = JointState {
            seq: 41,
            stamp_ns: 8_000_000,
            joint_count: 7,
            ..JointState::default()
        };
        state.q_rad[..7].copy_from_slice(&PANDA_READY_RAD);
        io.state = Some(state);
        io.requests.push((ModeRequest::Hold, None));
        io.phases.clear();
        let r = run_cycle(&mut ik, &mut io, 8_000_000, 2);
        // The hold came before the first state: refused (not ready), and
        // the cycle then went Idle on that state.
        assert_eq!(io.requests[0].1, Some(Err(ErrorCode::NotReady)));
        assert_eq!(r.mode, DaemonMode::Idle);
        let t = io.traces[1];
        assert_eq!((t.seq, t.stamp_ns), (2, 8_000_000));
        assert_eq!(t.mode_request_count, 1);
        assert_eq!(
            ModeRequest::from_trace_code(t.mode_requests[0]),
            Some(ModeRequest::Hold)
        );
        assert_eq!(t.joint_state_seq, 41);
        assert_eq!(io.commands.len(), 1);
        assert_eq!(t.output_seq, io.commands[0].seq);
        assert_eq!(
            t.flags,
            trace_flags::HAS_JOINT_STATE | trace_flags::HAS_OUTPUT
        );
        assert_eq!(
            io.phases,
            [
                IkPhase::Requests,
                IkPhase::ReceiveJointState,
                IkPhase::ReceiveSetpoint,
                IkPhase::ReceiveTracks,
                IkPhase::Solve,
                IkPhase::SendCommand,
                IkPhase::Trace,
                IkPhase::Other
            ]
        );
    }

    #[test]
    fn the_fault_word_counts_faults_and_keeps_the_newest_code() {
        let mut w = FaultWord::default();
        let mut report = crate::ik_loop::CycleReport {
            mode: DaemonMode::Idle,
            safety_flags: 0,
            ik_flags: 0,
            q_measured_rad: [0.0; shm_schemas::MAX_JOINTS],
            q_command_rad: [0.0; shm_schemas::MAX_JOINTS],
            fault: None,
            stale_events: 0,
            rejected: 0,
            ssm: crate::safety::ssm::SsmVerdict::FREE,
            ssm_counts: [0; 3],
            ssm_min_separation_m: f64::INFINITY,
        };
        assert_eq!(w.record(&report), None);
        report.fault = Some(ErrorCode::JointStateStale);
        assert_eq!(w.record(&report), Some((1 << 8) | 10));
        report.fault = Some(ErrorCode::FollowingError);
        assert_eq!(w.record(&report), Some((2 << 8) | 16));
        assert_eq!(w.word(), (2 << 8) | 16);
    }
}
