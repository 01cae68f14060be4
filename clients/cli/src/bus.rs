//! `apprentice bus list|echo|hz`: what is on the bus, what a service
//! carries, and at what rate; on a live bus or a replayed one (`apprentice
//! replay FILE --bus-prefix P`, then `--bus-prefix P` here).
//!
//! - `list`: every iceoryx2 service of the prefix ([`ipc::Service::list`])
//!   with its messaging pattern, payload type name, nodes, publishers and
//!   subscribers (notifiers and listeners for events), and for the
//!   Apprentice topics the rate over `--window-s`, measured by subscribing.
//! - `echo SERVICE`: each sample decoded by its type's layout (the field
//!   names of `shm_schemas`, as the recorder's exact channels name them),
//!   as `name: value` lines or, with `--json`, one object a line.
//! - `hz SERVICE`: per window the rate, the mean period and its jitter from
//!   the publisher's stamps, the largest gap and the samples the `seq`
//!   says were missed; a summary at the end (`--json`: one object).
//!
//! A service is named as the recorder's `--services` does (`joint_state`,
//! `apprentice/joint_state`, `camera/top`). Only subscribers are opened,
//! and only on services that exist: these commands never create a
//! service nor publish.

use std::process::ExitCode;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use apprentice_daemon::rt::{self, monotonic_ns};
use apprentice_recorder::bus::{Subscription, census};
use apprentice_recorder::catalog::{self, Service};
use apprentice_recorder::record::Sample;
use clap::{Args, Subcommand};
use iceoryx2::prelude::*;
use iceoryx2::service::Service as _;
use iceoryx2::service::static_config::messaging_pattern::MessagingPattern;
use serde_json::{Value, json};
use shm_schemas::services;

type AnyError = Box<dyn std::error::Error>;

/// `apprentice bus ...`.
#[derive(Debug, Subcommand)]
pub enum BusCmd {
    /// Every service on the bus: pattern, type, nodes, publishers,
    /// subscribers, rate.
    List(ListArgs),
    /// Print each sample of one service, decoded by its type.
    Echo(EchoArgs),
    /// Rate, period jitter, gaps and missed samples of one service.
    Hz(HzArgs),
}

/// `bus list`.
#[derive(Debug, Args)]
pub struct ListArgs {
    /// How long to count samples for the rates, s (0: no rates).
    #[arg(long, default_value_t = 1.0, value_parser = apprentice_daemon::numeric::finite)]
    window_s: f64,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

/// `bus echo`.
#[derive(Debug, Args)]
pub struct EchoArgs {
    /// The service (`joint_state`, `apprentice/joint_state`, `camera/top`).
    service: String,
    /// One JSON object a line instead of `name: value` lines.
    #[arg(long)]
    json: bool,
    /// Stop after this many samples.
    #[arg(long)]
    count: Option<u64>,
    /// Stop after this long, s (default: until Ctrl-C).
    #[arg(long, value_parser = apprentice_daemon::numeric::finite)]
    duration_s: Option<f64>,
    /// Wait this long for the service to appear, s.
    #[arg(long, default_value_t = 5.0, value_parser = apprentice_daemon::numeric::finite)]
    wait_s: f64,
}

/// `bus hz`.
#[derive(Debug, Args)]
pub struct HzArgs {
    /// The service (`joint_state`, `apprentice/joint_state`, `camera/top`).
    service: String,
    /// Length of one reported window, s.
    #[arg(long, default_value_t = 1.0, value_parser = apprentice_daemon::numeric::finite)]
    window_s: f64,
    /// Stop after this long, s (default: until Ctrl-C).
    #[arg(long, value_parser = apprentice_daemon::numeric::finite)]
    duration_s: Option<f64>,
    /// Wait this long for the service to appear, s.
    #[arg(long, default_value_t = 5.0, value_parser = apprentice_daemon::numeric::finite)]
    wait_s: f64,
    /// Print only the summary, as one JSON object.
    #[arg(long)]
    json: bool,
}

/// Runs `apprentice bus ...`.
///
/// # Errors
/// A bad argument or bus failure, saying which.
pub fn run(prefix: Option<&str>, cmd: &BusCmd) -> Result<ExitCode, AnyError> {
    let config = services::bus_config(prefix)?;
    match cmd {
        BusCmd::List(a) => list(&config, a),
        BusCmd::Echo(a) => echo(&config, a),
        BusCmd::Hz(a) => hz(&config, a),
    }
}

fn check_s(flag: &str, v: f64, lo: f64, hi: f64) -> Result<Duration, AnyError> {
    if !(lo..=hi).contains(&v) {
        return Err(format!("{flag} {v}: must be within {lo}..={hi} s").into());
    }
    Ok(Duration::from_secs_f64(v))
}

fn node(config: &iceoryx2::config::Config) -> Result<Node<ipc::Service>, AnyError> {
    Ok(services::node::<ipc::Service>(
        &format!("apprentice-bus-{}", std::process::id()),
        config,
    )?)
}

/// The one catalog service `name` names.
fn one_service(name: &str) -> Result<Service, AnyError> {
    let hits = catalog::select(&[name.to_owned()]).map_err(|_| {
        format!(
            "SERVICE {name:?}: no such topic; known: {}",
            Service::ALL
                .iter()
                .map(|s| s.short_name())
                .collect::<Vec<_>>()
                .join(", ")
        )
    })?;
    match hits.as_slice() {
        [one] => Ok(*one),
        many => Err(format!(
            "SERVICE {name:?} names {} topics ({}); name one",
            many.len(),
            many.iter()
                .map(|s| s.short_name())
                .collect::<Vec<_>>()
                .join(", ")
        )
        .into()),
    }
}

/// Subscribes to `service`, waiting up to `wait` for it to appear.
fn subscribe(
    service: Service,
    node: &Node<ipc::Service>,
    config: &iceoryx2::config::Config,
    wait: Duration,
) -> Result<Subscription, AnyError> {
    let t0 = Instant::now();
    loop {
        if let Some(s) = Subscription::open(service, node, config)? {
            return Ok(s);
        }
        if t0.elapsed() >= wait {
            return Err(format!(
                "{} is not on bus prefix '{}' (waited {:.1} s; `apprentice bus list` shows what is)",
                service.service_name(),
                config.global.prefix,
                wait.as_secs_f64()
            )
            .into());
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// What `echo` and `hz` read: one service, subscribed, and when to stop.
struct Stream {
    service: Service,
    duration: Option<Duration>,
    stop: &'static std::sync::atomic::AtomicBool,
    sub: Subscription,
    // The subscription's node, declared after it: dropped after it.
    _node: Node<ipc::Service>,
}

impl Stream {
    fn open(
        config: &iceoryx2::config::Config,
        name: &str,
        wait_s: f64,
        duration_s: Option<f64>,
    ) -> Result<Self, AnyError> {
        let service = one_service(name)?;
        let wait = check_s("--wait-s", wait_s, 0.0, 3600.0)?;
        let duration = duration_s
            .map(|d| check_s("--duration-s", d, 0.0, 1e6))
            .transpose()?;
        let stop = rt::install_stop_signals()?;
        let node = node(config)?;
        let sub = subscribe(service, &node, config, wait)?;
        Ok(Self {
            service,
            duration,
            stop,
            _node: node,
            sub,
        })
    }
}

struct Listed {
    name: String,
    pattern: &'static str,
    type_name: String,
    nodes: usize,
    ports: Option<(usize, usize)>,
    rate_hz: Option<f64>,
}

fn list(config: &iceoryx2::config::Config, a: &ListArgs) -> Result<ExitCode, AnyError> {
    let window = check_s("--window-s", a.window_s, 0.0, 60.0)?;
    let node = node(config)?;
    let mut found: Vec<Listed> = Vec::new();
    ipc::Service::list(config, |d| {
        let s = &d.static_details;
        let (pattern, type_name) = match s.messaging_pattern() {
            MessagingPattern::PublishSubscribe(c) => {
                let t = c.message_type_details();
                let header = t.user_header.type_name().to_string();
                let payload = t.payload.type_name().to_string();
                // A slice of bytes with a typed header (the camera).
                let name = if header == "()" {
                    payload
                } else {
                    format!("{header} + [{payload}]")
                };
                ("publish-subscribe", name)
            }
            MessagingPattern::Event(_) => ("event", String::new()),
            MessagingPattern::RequestResponse(c) => (
                "request-response",
                c.request_message_type_details()
                    .payload
                    .type_name()
                    .to_string(),
            ),
            _ => ("other", String::new()),
        };
        found.push(Listed {
            name: s.name().to_string(),
            pattern,
            type_name,
            // This process's node is not on any service yet.
            nodes: d.dynamic_details.as_ref().map_or(0, |x| x.nodes.len()),
            ports: None,
            rate_hz: None,
        });
        CallbackProgression::Continue
    })
    .map_err(|e| {
        format!(
            "listing the services of prefix '{}': {e:?}",
            config.global.prefix
        )
    })?;
    found.sort_by(|x, y| x.name.cmp(&y.name));
    // Port counts before this process subscribes.
    for f in &mut found {
        match f.pattern {
            "publish-subscribe" => {
                if let Some(service) = Service::ALL
                    .into_iter()
                    .find(|s| s.service_name() == f.name)
                {
                    f.ports = census(service, &node).ok();
                }
            }
            "event" => {
                if let Ok(name) = ServiceName::new(&f.name)
                    && let Ok(e) = node.service_builder(&name).event().open()
                {
                    let d = e.dynamic_config();
                    f.ports = Some((d.number_of_notifiers(), d.number_of_listeners()));
                }
            }
            _ => {}
        }
    }
    // Rates: subscribe to every Apprentice topic listed, count a window.
    if !window.is_zero() {
        let mut subs: Vec<(usize, Subscription, u64)> = Vec::new();
        for (i, f) in found.iter().enumerate() {
            if let Some(service) = Service::ALL
                .into_iter()
                .find(|s| s.service_name() == f.name)
                && let Ok(Some(sub)) = Subscription::open(service, &node, config)
            {
                subs.push((i, sub, 0));
            }
        }
        // Samples already waiting (a history) are not the rate.
        for (_, sub, _) in &subs {
            let _ = sub.drain(|_| {});
        }
        let t0 = Instant::now();
        while t0.elapsed() < window {
            std::thread::sleep(Duration::from_millis(2));
            for (_, sub, n) in &mut subs {
                let _ = sub.drain(|_| *n += 1);
            }
        }
        let secs = t0.elapsed().as_secs_f64();
        for (i, _, n) in &subs {
            found[*i].rate_hz = Some(*n as f64 / secs);
        }
    }
    if a.json {
        let services: Vec<Value> = found
            .iter()
            .map(|f| {
                json!({
                    "service": f.name,
                    "pattern": f.pattern,
                    "type": f.type_name,
                    "nodes": f.nodes,
                    "publishers": f.ports.map(|p| p.0),
                    "subscribers": f.ports.map(|p| p.1),
                    "rate_hz": f.rate_hz.map(|r| (r * 10.0).round() / 10.0),
                })
            })
            .collect();
        println!(
            "{}",
            json!({"bus_prefix": config.global.prefix.to_string(), "window_s": a.window_s, "services": services})
        );
        return Ok(ExitCode::SUCCESS);
    }
    if found.is_empty() {
        println!(
            "no services on bus prefix '{}' (is the daemon up? `apprentice up`)",
            config.global.prefix
        );
        return Ok(ExitCode::SUCCESS);
    }
    println!(
        "{:<32} {:<17} {:<40} {:>5} {:>7} {:>7}",
        "SERVICE", "PATTERN", "TYPE", "NODES", "PUB/SUB", "RATE Hz"
    );
    for f in &found {
        let ports = f.ports.map_or("-".to_owned(), |(p, s)| format!("{p}/{s}"));
        let rate = f.rate_hz.map_or("-".to_owned(), |r| format!("{r:.1}"));
        println!(
            "{:<32} {:<17} {:<40} {:>5} {:>7} {:>7}",
            f.name, f.pattern, f.type_name, f.nodes, ports, rate
        );
    }
    println!(
        "(events: notifiers/listeners; rates over {:.1} s)",
        a.window_s
    );
    Ok(ExitCode::SUCCESS)
}

/// `name: value` lines of a decoded sample, nested names joined by `.`.
fn text_lines(prefix: &str, v: &Value, out: &mut Vec<String>) {
    match v {
        Value::Object(m) => {
            for (k, x) in m {
                let name = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                text_lines(&name, x, out);
            }
        }
        Value::Array(a) if a.iter().any(|x| x.is_object()) => {
            for (i, x) in a.iter().enumerate() {
                text_lines(&format!("{prefix}[{i}]"), x, out);
            }
        }
        other => out.push(format!("{prefix}: {other}")),
    }
}

fn echo(config: &iceoryx2::config::Config, a: &EchoArgs) -> Result<ExitCode, AnyError> {
    let st = Stream::open(config, &a.service, a.wait_s, a.duration_s)?;
    let (service, duration, stop, sub) = (st.service, st.duration, st.stop, &st.sub);
    let t0 = Instant::now();
    let mut printed = 0u64;
    let mut lines = Vec::new();
    'outer: while !stop.load(Ordering::Relaxed) && duration.is_none_or(|d| t0.elapsed() < d) {
        let mut batch: Vec<Sample> = Vec::new();
        sub.drain(|s| batch.push(s))
            .map_err(|e| format!("receiving {}: {e:?}", service.service_name()))?;
        for s in batch {
            let v = s.to_json();
            if a.json {
                println!(
                    "{}",
                    json!({"service": service.service_name(), "sample": v})
                );
            } else {
                lines.clear();
                text_lines("", &v, &mut lines);
                println!("--- {} seq {}", service.service_name(), s.seq());
                for l in &lines {
                    println!("{l}");
                }
            }
            printed += 1;
            if a.count.is_some_and(|c| printed >= c) {
                break 'outer;
            }
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    Ok(ExitCode::SUCCESS)
}

/// Rate statistics over a set of samples.
#[derive(Debug, Default, Clone)]
struct Window {
    samples: u64,
    missed: u64,
    /// Stamp differences of consecutive samples, ns.
    periods_ns: Vec<u64>,
    last: Option<(u64, u64)>,
}

impl Window {
    fn note(&mut self, seq: u64, stamp_ns: u64) {
        self.samples += 1;
        if let Some((q0, s0)) = self.last {
            if seq > q0 + 1 {
                self.missed += seq - q0 - 1;
            }
            if stamp_ns > s0 {
                self.periods_ns.push(stamp_ns - s0);
            }
        }
        self.last = Some((seq, stamp_ns));
    }

    fn json(&self, secs: f64) -> Value {
        let n = self.periods_ns.len();
        let mean = (n > 0).then(|| self.periods_ns.iter().sum::<u64>() as f64 / n as f64);
        let std = mean.filter(|_| n > 1).map(|m| {
            (self
                .periods_ns
                .iter()
                .map(|&p| (p as f64 - m).powi(2))
                .sum::<f64>()
                / (n - 1) as f64)
                .sqrt()
        });
        let ms = |ns: f64| (ns * 1e-3).round() / 1e3;
        json!({
            "samples": self.samples,
            "rate_hz": (self.samples as f64 / secs * 100.0).round() / 100.0,
            "period_mean_ms": mean.map(ms),
            "period_std_ms": std.map(ms),
            "period_min_ms": self.periods_ns.iter().min().map(|&p| ms(p as f64)),
            "largest_gap_ms": self.periods_ns.iter().max().map(|&p| ms(p as f64)),
            "missed": self.missed,
        })
    }
}

fn hz(config: &iceoryx2::config::Config, a: &HzArgs) -> Result<ExitCode, AnyError> {
    let window = check_s("--window-s", a.window_s, 0.1, 3600.0)?;
    let st = Stream::open(config, &a.service, a.wait_s, a.duration_s)?;
    let (service, duration, stop, sub) = (st.service, st.duration, st.stop, &st.sub);
    let _ = sub.drain(|_| {});
    let t0 = Instant::now();
    let mut total = Window::default();
    let mut win = Window::default();
    let mut win_start = Instant::now();
    let start_ns = monotonic_ns();
    while !stop.load(Ordering::Relaxed) && duration.is_none_or(|d| t0.elapsed() < d) {
        std::thread::sleep(Duration::from_millis(1));
        sub.drain(|s| {
            total.note(s.seq(), s.stamp_ns());
            win.note(s.seq(), s.stamp_ns());
        })
        .map_err(|e| format!("receiving {}: {e:?}", service.service_name()))?;
        if win_start.elapsed() >= window {
            if !a.json {
                let j = win.json(win_start.elapsed().as_secs_f64());
                eprintln!(
                    "{}: {} Hz, period {} ms (std {} ms), largest gap {} ms, missed {}",
                    service.service_name(),
                    j["rate_hz"],
                    j["period_mean_ms"],
                    j["period_std_ms"],
                    j["largest_gap_ms"],
                    j["missed"]
                );
            }
            // The next window starts from this one's last sample.
            win = Window {
                last: win.last,
                ..Window::default()
            };
            win_start = Instant::now();
        }
    }
    let secs = (monotonic_ns() - start_ns) as f64 * 1e-9;
    let mut summary = total.json(secs);
    summary["service"] = json!(service.service_name());
    summary["duration_s"] = json!((secs * 1e3).round() / 1e3);
    println!("{summary}");
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_window_counts_rate_period_gaps_and_missed_samples() {
        let mut w = Window::default();
        // 250 Hz with one sample lost (seq 4) and one late (+2 ms).
        for (seq, stamp_ms) in [(1, 0), (2, 4), (3, 8), (5, 16), (6, 22)] {
            w.note(seq, stamp_ms * 1_000_000);
        }
        let j = w.json(0.5);
        assert_eq!(j["samples"], 5);
        assert_eq!(j["rate_hz"], 10.0);
        assert_eq!(j["missed"], 1);
        assert_eq!(j["period_mean_ms"], 5.5);
        assert_eq!(j["period_min_ms"], 4.0);
        assert_eq!(j["largest_gap_ms"], 8.0);
    }

    #[test]
    fn one_service_names_a_topic_and_says_what_is_known_otherwise() {
        assert_eq!(one_service("joint_state").unwrap(), Service::JointState);
        assert_eq!(
            one_service("apprentice/camera/top").unwrap(),
            Service::CameraTop
        );
        let e = one_service("nope").unwrap_err().to_string();
        assert!(
            e.contains("no such topic") && e.contains("joint_state"),
            "{e}"
        );
        let e = one_service("joint_*").unwrap_err().to_string();
        assert!(e.contains("names 2 topics"), "{e}");
    }

    #[test]
    fn text_lines_flatten_nested_fields() {
        let mut out = Vec::new();
        text_lines(
            "",
            &json!({"seq": 3, "q_rad": [0.5, 1.0], "tracks": [{"id": 1}]}),
            &mut out,
        );
        assert_eq!(out, vec!["q_rad: [0.5,1.0]", "seq: 3", "tracks[0].id: 1"]);
    }
}
