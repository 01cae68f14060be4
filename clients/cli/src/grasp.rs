//! `apprentice teach grasp` (a teacher answering the grasp learner's
//! demonstration requests: the simulated one, or a person with recorded
//! files) and `apprentice learn grasp` through the real processes.

use std::io::{BufRead, Write};
use std::path::Path;
use std::process::{Command, ExitCode};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::Duration;

use apprentice_daemon::rt;
use apprentice_learner::bus::teacher_ports::{Answer, TeacherPorts, from_recorded};
use apprentice_learner::iedl::experiment::GraspTeacher;
use apprentice_learner::lfd::demo::Demonstration;
use serde_json::json;

use crate::AnyError;
use crate::supervise::{Stack, UpOptions, sibling_binary};

/// Options of `apprentice teach grasp`.
pub struct TeachGraspOptions {
    /// The simulated teacher answers (else a person, on stdin).
    pub simulated: bool,
    /// The simulated teacher's object stands this far (std) from the
    /// robot's, m.
    pub placement_m: f64,
    /// Stop after this many answers.
    pub count: Option<usize>,
    /// One JSON object per answer on stdout.
    pub json: bool,
}

/// `apprentice teach grasp`: answers demonstration requests until Ctrl-C
/// (or `count` answers).
pub fn teach(prefix: Option<&str>, o: &TeachGraspOptions) -> Result<ExitCode, AnyError> {
    if !(o.placement_m.is_finite() && (0.0..=0.1).contains(&o.placement_m)) {
        return Err(format!("--placement-m {}: must be 0..=0.1 m", o.placement_m).into());
    }
    let stop = rt::install_stop_signals()?;
    let mut ports = TeacherPorts::connect(prefix)?;
    let teacher = GraspTeacher {
        placement_m: o.placement_m,
        ..GraspTeacher::default()
    };
    let who = if o.simulated {
        "the simulated teacher"
    } else {
        "you"
    };
    eprintln!(
        "apprentice teach grasp: {who} will answer the grasp learner's demonstration requests; Ctrl-C stops"
    );
    // Only a person's answers are read; the simulated teacher never asks.
    let lines = (!o.simulated).then(StdinLines::spawn);
    let mut answered = 0usize;
    while !stop.load(Ordering::Relaxed) && o.count.is_none_or(|c| answered < c) {
        let Some(req) = ports.next_request(Duration::from_millis(200))? else {
            continue;
        };
        let [x, y] = req.object_base_p_m;
        let answer = if o.simulated {
            Answer::Demonstrate(teacher.demonstrate_near([x, y], req.teacher_seed))
        } else {
            let indicator = if req.degraded_value.is_nan() {
                "no successful grasp yet".to_string()
            } else {
                format!("expected degraded value {:.3} < 0.8", req.degraded_value)
            };
            eprintln!(
                "\nThe robot asks for a demonstration (trial {}, {indicator}): grasp an object at x {x:.3} m, y {y:.3} m.",
                req.trial
            );
            let lines = lines.as_ref().ok_or("no input to ask a person on")?;
            match ask_person(&mut || lines.next(stop))? {
                Some(a) => a,
                None => {
                    // Ctrl-C at the prompt: the learner is not left
                    // waiting for this request.
                    ports.answer(&req, &Answer::Decline)?;
                    eprintln!("\nstopped: request {} declined", req.request_id);
                    break;
                }
            }
        };
        let samples = match &answer {
            Answer::Demonstrate(d) => d.t_s.len(),
            Answer::Decline => 0,
        };
        ports.answer(&req, &answer)?;
        answered += 1;
        if o.json {
            println!(
                "{}",
                json!({
                    "request_id": req.request_id,
                    "trial": req.trial,
                    "object_m": [x, y],
                    "declined": samples == 0,
                    "samples": samples,
                })
            );
        } else {
            eprintln!(
                "answered request {} (trial {}, object at {x:.3}, {y:.3}): {}",
                req.request_id,
                req.trial,
                if samples == 0 {
                    "declined".to_string()
                } else {
                    format!("{samples} samples")
                }
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// One line of a person's input, or why there is none.
#[derive(Debug)]
enum Input {
    Line(String),
    /// The input ended (stdin closed).
    End,
    /// Ctrl-C (SIGINT / SIGTERM).
    Stopped,
}

/// Stdin's lines, read on a thread of their own: std's `read_line`
/// retries a read that a signal interrupted, so a prompt read in place
/// would not notice Ctrl-C until the person pressed Enter.
struct StdinLines {
    rx: mpsc::Receiver<std::io::Result<String>>,
}

impl StdinLines {
    fn spawn() -> Self {
        let (tx, rx) = mpsc::sync_channel(1);
        // The thread ends when stdin does, or at the process's exit while
        // it blocks in a read (nothing of it needs to be cleaned up).
        std::thread::spawn(move || {
            for line in std::io::stdin().lock().lines() {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Self { rx }
    }

    /// The next line, or [`Input::Stopped`] as soon as `stop` is set.
    fn next(&self, stop: &AtomicBool) -> std::io::Result<Input> {
        loop {
            if stop.load(Ordering::Relaxed) {
                return Ok(Input::Stopped);
            }
            match self.rx.recv_timeout(Duration::from_millis(50)) {
                Ok(line) => return line.map(Input::Line),
                Err(mpsc::RecvTimeoutError::Timeout) => {}
                Err(mpsc::RecvTimeoutError::Disconnected) => return Ok(Input::End),
            }
        }
    }
}

/// Asks on stderr for a demonstration file (or "skip") until one is valid;
/// None when stopped (Ctrl-C) at the prompt.
fn ask_person(
    next: &mut impl FnMut() -> std::io::Result<Input>,
) -> Result<Option<Answer>, AnyError> {
    loop {
        eprint!(
            "Demonstration CSV (t_s,x_m,y_m,z_m[,qx,qy,qz,qw],gripper; gripper = hand opening 0..1), or 'skip' to decline: "
        );
        std::io::stderr().flush().ok();
        let line = match next()? {
            Input::Line(line) => line,
            Input::End => {
                // End of input: decline rather than leave the robot waiting.
                eprintln!("(end of input: declined)");
                return Ok(Some(Answer::Decline));
            }
            Input::Stopped => return Ok(None),
        };
        let line = line.trim();
        if line.eq_ignore_ascii_case("skip") {
            return Ok(Some(Answer::Decline));
        }
        match Demonstration::from_csv_file(Path::new(line))
            .map_err(|e| e.to_string())
            .and_then(|d| from_recorded(&d).map_err(|e| format!("{line}: {e}")))
        {
            Ok(d) => return Ok(Some(Answer::Demonstrate(d))),
            Err(e) => eprintln!("not used: {e}"),
        }
    }
}

/// Options of `apprentice learn grasp` through the real processes.
pub struct FullSystemOptions<'a> {
    /// The learner's arguments after `grasp` (experiment, seeds, trials,
    /// outputs).
    pub learner_args: Vec<String>,
    /// The simulated teacher answers (else a person runs `apprentice teach
    /// grasp` in another terminal).
    pub simulated_teacher: bool,
    /// The experiment (for the teacher's placement).
    pub experiment: Option<&'a str>,
    /// Record the run to this MCAP file.
    pub record: Option<&'a Path>,
}

/// `apprentice learn grasp` (not headless): starts the daemon, sim-servo,
/// sim-world and the teacher, and runs the learner process on the bus.
pub fn learn_full_system(up: &UpOptions, o: FullSystemOptions) -> Result<ExitCode, AnyError> {
    let mut up = up.clone();
    // The grasp scene needs no obstacles moving over the table.
    up.world_args = Some(vec![
        "--obstacle".into(),
        "static".into(),
        "--obstacle-at".into(),
        "0.75,-0.35".into(),
        "--single-obstacle".into(),
    ]);
    eprintln!(
        "apprentice: starting apprentice-daemon, apprentice-sim-servo and apprentice-sim-world ..."
    );
    let mut stack = Stack::start(&up)?;
    let prefix = stack.prefix.clone();
    // The workspace experiment's teacher demonstrates at a similar place.
    let placement = if o.experiment == Some("workspace") {
        "0.01"
    } else {
        "0"
    };
    if o.simulated_teacher {
        let me = std::env::current_exe()?;
        stack.spawn_child(
            "apprentice teach grasp --simulated",
            &me,
            &[
                "--bus-prefix".into(),
                prefix.clone(),
                "teach".into(),
                "grasp".into(),
                "--simulated".into(),
                "--placement-m".into(),
                placement.into(),
            ],
            true,
        )?;
    } else {
        eprintln!(
            "apprentice: answer the robot's demonstration requests with `apprentice --bus-prefix {prefix} teach grasp` in another terminal"
        );
    }
    let bin = sibling_binary("apprentice-learner")?;
    let mut args = vec![
        "grasp".to_string(),
        "--bus".into(),
        "--prefix".into(),
        prefix,
    ];
    args.extend(o.learner_args);
    // `--record FILE`: the recorder starts once the stack is up and is
    // stopped after the learner; its summary joins the output.
    let recording = match o.record {
        Some(path) => Some(crate::record::RunRecording::start(
            &stack.prefix,
            path,
            &up,
            &crate::record::seeds_from_args(&args),
        )?),
        None => None,
    };
    let status = crate::record::run_child_recorded(Command::new(&bin).args(&args), recording)
        .map_err(|e| format!("{}: {e}", bin.display()))?;
    if let Some((name, st)) = stack.exited_child() {
        eprintln!(
            "apprentice: {name} exited during the experiment ({st}){}",
            stack.said(name)
        );
    }
    stack.stop();
    Ok(ExitCode::from(
        status
            .code()
            .and_then(|c| u8::try_from(c).ok())
            .unwrap_or(1),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `text`'s lines as a person's input, then its end.
    fn lines_of(text: &str) -> impl FnMut() -> std::io::Result<Input> + '_ {
        let mut lines = text.lines();
        move || Ok(lines.next().map_or(Input::End, |l| Input::Line(l.into())))
    }

    #[test]
    fn a_person_may_decline_or_retry_after_a_bad_file() {
        let dir = std::env::temp_dir().join(format!("apprentice-grasp-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let no_gripper = dir.join("no_gripper.csv");
        std::fs::write(
            &no_gripper,
            "t_s,x_m,y_m,z_m\n0,0.2,0.3,0.1\n0.1,0.3,0.2,0.1\n",
        )
        .unwrap();
        let good = dir.join("good.csv");
        let mut text = String::from("t_s,x_m,y_m,z_m,gripper\n");
        for i in 0..=20 {
            let s = i as f64 / 20.0;
            text += &format!(
                "{},{},{},0.1,{}\n",
                i as f64 * 0.05,
                0.2 + 0.3 * s,
                0.3 - 0.3 * s,
                0.9 - 0.9 * s
            );
        }
        std::fs::write(&good, text).unwrap();
        let input = format!(
            "{}\nmissing.csv\n{}\n",
            no_gripper.display(),
            good.display()
        );
        match ask_person(&mut lines_of(&input)).unwrap() {
            Some(Answer::Demonstrate(d)) => assert_eq!(d.t_s.len(), 21),
            other => panic!("the good file was not taken: {other:?}"),
        }
        assert_eq!(
            ask_person(&mut lines_of("skip\n")).unwrap(),
            Some(Answer::Decline)
        );
        assert_eq!(
            ask_person(&mut lines_of("")).unwrap(),
            Some(Answer::Decline)
        );
        // Ctrl-C after a bad file: no answer, the caller declines and stops.
        let mut inputs = vec![Input::Line("missing.csv".into()), Input::Stopped].into_iter();
        assert_eq!(
            ask_person(&mut || Ok(inputs.next().unwrap())).unwrap(),
            None
        );
        std::fs::remove_dir_all(&dir).ok();
    }
}
