//! `apprentice-replay`: republishes a recording's exact channels on the bus
//! with their original timing.
//!
//! Thin adapter over [`apprentice_recorder::replay`]: reads the file,
//! checks all of it before publishing anything, opens one publisher per
//! recorded service (refusing a service whose publisher slot is taken:
//! `joint_state` while a sim-servo runs), then publishes each sample at its
//! recorded log-time offset divided by `--speed` (or back to back with
//! `--as-fast-as-possible`). SIGINT / SIGTERM stop it between samples.
//! Prints what it published (`--json`: one JSON object on stdout). Exit
//! code 0; bad arguments, a bad file or a refused publisher 2.
//!
//! `--reexecute` publishes nothing: it runs the daemon's task and IK steps
//! on the recorded inputs ([`apprentice_recorder::reexec`]) and compares
//! their outputs with the recorded ones byte for byte. Exit code 0 when
//! every output is identical, 1 on a difference, 2 when it cannot be done.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use apprentice_recorder::catalog;
use apprentice_recorder::reexec;
use apprentice_recorder::replay::{self, FileEnd, Pace, ReplayOptions, ReplaySummary};
use clap::Parser;

/// Republishes a recording's exact `#[repr(C)]` channels on the Apprentice
/// bus with their original timing.
#[derive(Debug, Parser)]
#[command(
    name = "apprentice-replay",
    version,
    about,
    allow_negative_numbers = true
)]
struct Args {
    /// The recording (an apprentice-recorder MCAP file).
    file: PathBuf,
    /// Replay speed: the recorded time between samples is divided by this.
    #[arg(long, default_value_t = 1.0, value_parser = parse_speed, conflicts_with = "as_fast_as_possible")]
    speed: f64,
    /// Publish back to back, ignoring the recorded timing (readers that do
    /// not keep up lose samples, as on the live bus).
    #[arg(long)]
    as_fast_as_possible: bool,
    /// Services to replay: full names, short names or topics, `*` as a
    /// wildcard (default: every recorded service).
    #[arg(long, num_args = 1.., value_name = "PATTERN")]
    services: Vec<String>,
    /// Before the first sample, wait up to S seconds until every replayed
    /// service has a reader.
    #[arg(long, value_name = "S", value_parser = parse_seconds)]
    wait_for_readers: Option<Duration>,
    /// After the last sample, keep publishing ports open this long so
    /// readers can take the newest samples (a gone publisher's samples
    /// cannot be received), s.
    #[arg(long, value_name = "S", default_value = "0.5", value_parser = parse_seconds)]
    linger: Duration,
    /// iceoryx2 prefix of the bus (default: $APPRENTICE_BUS_PREFIX, else
    /// `apprentice_`).
    #[arg(long)]
    bus_prefix: Option<String>,
    /// Instead of publishing: re-run the daemon's task and IK steps on the
    /// recorded inputs and compare their outputs with the recorded ones,
    /// byte for byte (needs a recording started before the daemon).
    #[arg(long, conflicts_with_all = ["speed", "as_fast_as_possible", "services", "wait_for_readers"])]
    reexecute: bool,
    /// With --reexecute: use this daemon configuration instead of the
    /// recorded one (what-if: the report shows where the outputs first
    /// differ).
    #[arg(long, value_name = "FILE", requires = "reexecute")]
    daemon_config: Option<PathBuf>,
    /// With --reexecute: sleep this long before each task step, as the
    /// live thread sleeps between cycles (its caches go cold); the report's
    /// `task_step_time` compares the live step time with the re-executed one.
    #[arg(long, value_name = "MS", default_value_t = 0.0, requires = "reexecute", value_parser = apprentice_daemon::numeric::pace_ms)]
    task_pace_ms: f64,
    /// Print the summary as one JSON object on stdout.
    #[arg(long)]
    json: bool,
}

fn parse_speed(s: &str) -> Result<f64, String> {
    apprentice_daemon::numeric::replay_factor(s)
}

fn parse_seconds(s: &str) -> Result<Duration, String> {
    // 0 is allowed here (do not wait); the rest as every timeout.
    if apprentice_daemon::numeric::finite(s) == Ok(0.0) {
        return Ok(Duration::ZERO);
    }
    apprentice_daemon::numeric::timeout(s)
}

#[derive(Debug, thiserror::Error)]
enum AppError {
    #[error(transparent)]
    Services(#[from] catalog::NoMatch),
    #[error("{file}: {source}")]
    Replay {
        file: String,
        #[source]
        source: replay::ReplayError,
    },
    #[error("{0}")]
    Other(String),
}

fn run(args: &Args) -> Result<ReplaySummary, AppError> {
    let services = catalog::select(&args.services)?;
    let name = args.file.display().to_string();
    let wrap = |source| AppError::Replay {
        file: name.clone(),
        source,
    };
    let buf = std::fs::read(&args.file).map_err(|source| {
        wrap(replay::ReplayError::Read {
            path: name.clone(),
            source,
        })
    })?;
    let config = shm_schemas::services::bus_config(args.bus_prefix.as_deref())
        .map_err(|e| wrap(e.into()))?;
    apprentice_daemon::rt::install_stop_signals()
        .map_err(|e| AppError::Other(format!("signal handler: {}: {}", e.step, e.reason)))?;
    let options = ReplayOptions {
        config,
        services,
        pace: if args.as_fast_as_possible {
            Pace::AsFastAsPossible
        } else {
            Pace::Speed(args.speed)
        },
        wait_for_readers: args.wait_for_readers,
        linger: args.linger,
    };
    replay::replay(
        &name,
        &buf,
        &options,
        apprentice_daemon::rt::stop_requested,
        |line| eprintln!("apprentice-replay: {line}"),
    )
    .map_err(wrap)
}

fn print_summary(s: &ReplaySummary) {
    eprintln!(
        "apprentice-replay: published {} samples of {} in {:.2} s (recorded span {:.2} s, pace {}) on prefix '{}'{}",
        s.published,
        s.file,
        s.duration_s,
        s.recorded_span_s,
        s.pace,
        s.bus_prefix,
        if s.interrupted { " (interrupted)" } else { "" }
    );
    if let FileEnd::Damaged { at, reason } = &s.file_end {
        eprintln!("  the file stops {at}: {reason}");
    }
    if let Some(l) = &s.lateness_ns {
        eprintln!(
            "  send lateness after the due time: p50 {:.1} us  p99 {:.1} us  max {:.1} us",
            l.p50 as f64 / 1e3,
            l.p99 as f64 / 1e3,
            l.max as f64 / 1e3
        );
    }
    eprintln!(
        "  {:<34} {:>9} {:>10} {:>12}",
        "service", "in file", "published", "subscribers"
    );
    for v in &s.services {
        eprintln!(
            "  {:<34} {:>9} {:>10} {:>12}",
            v.service, v.in_file, v.published, v.subscribers
        );
    }
}

fn print_reexec(r: &reexec::ReexecReport) {
    eprintln!(
        "apprentice-replay: re-executed {} ({}, task {}, robot {}): {}",
        r.file,
        r.daemon_config_origin,
        r.task_config_origin,
        r.robot,
        if r.identical {
            "every output identical"
        } else {
            "OUTPUTS DIFFER"
        }
    );
    if let FileEnd::Damaged { at, reason } = &r.file_end {
        eprintln!("  THE FILE IS DAMAGED {at}: {reason}; the cycles before it were re-executed");
    }
    let t = &r.task_step_time;
    if t.cycles > 0 {
        eprintln!(
            "  task step, us (p50 / p99 / p99.9 / max), {} cycles: live {:.1} / {:.1} / {:.1} / {:.1}, re-executed (pace {} ms) {:.1} / {:.1} / {:.1} / {:.1}",
            t.cycles,
            t.live_p50_us,
            t.live_p99_us,
            t.live_p999_us,
            t.live_max_us,
            t.pace_ms,
            t.replay_p50_us,
            t.replay_p99_us,
            t.replay_p999_us,
            t.replay_max_us
        );
    }
    for l in [&r.task, &r.ik] {
        eprintln!(
            "  {:<24} {:>7} cycles ({} at the file's end not re-executed), {:>7} of {} recorded outputs compared, {:>7} identical",
            l.trace, l.cycles, l.tail_cycles, l.outputs, l.recorded_outputs, l.identical
        );
        if let Some(d) = &l.first_difference {
            eprintln!(
                "    first difference: cycle {}, output seq {}, field {}: recorded {} / re-executed {}",
                d.cycle, d.output_seq, d.field, d.recorded, d.reexecuted
            );
        }
    }
}

fn run_reexec(args: &Args) -> ExitCode {
    let name = args.file.display().to_string();
    let result = std::fs::read(&args.file)
        .map_err(|source| {
            reexec::ReexecError::Read(replay::ReplayError::Read {
                path: name.clone(),
                source,
            })
        })
        .and_then(|buf| {
            let config = match &args.daemon_config {
                None => None,
                Some(p) => Some((
                    p.display().to_string(),
                    std::fs::read_to_string(p).map_err(|source| {
                        reexec::ReexecError::Read(replay::ReplayError::Read {
                            path: p.display().to_string(),
                            source,
                        })
                    })?,
                )),
            };
            let pace = std::time::Duration::from_secs_f64(args.task_pace_ms * 1e-3);
            let progress = apprentice_daemon::progress::Progress::new("re-execution", None);
            progress.set_message("the task and IK steps on the recorded inputs");
            let r = progress.while_running(|| reexec::reexecute_paced(&name, &buf, config, pace));
            progress.finish_and_clear();
            r
        });
    match result {
        Ok(r) => {
            if args.json {
                match serde_json::to_string(&r) {
                    Ok(s) => println!("{s}"),
                    Err(e) => eprintln!("apprentice-replay: error: summary: {e}"),
                }
            } else {
                print_reexec(&r);
            }
            if r.identical {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(1)
            }
        }
        Err(e) => {
            eprintln!("apprentice-replay: error: {name}: {e}");
            ExitCode::from(2)
        }
    }
}

fn main() -> ExitCode {
    let args: Args = apprentice_daemon::numeric::parse_args();
    if args.reexecute {
        return run_reexec(&args);
    }
    match run(&args) {
        Ok(summary) => {
            if args.json {
                match serde_json::to_string(&summary) {
                    Ok(s) => println!("{s}"),
                    Err(e) => eprintln!("apprentice-replay: error: summary: {e}"),
                }
            } else {
                print_summary(&summary);
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("apprentice-replay: error: {e}");
            ExitCode::from(2)
        }
    }
}
