//! Progress of long commands, for the tools (never a loop): a bar on a
//! terminal, a line every few seconds on stderr otherwise.
//!
//! `apprentice demo pick-place` ran 14 s and `learn grasp` minutes without
//! a word when their stderr was not a terminal (CI, a log file, a pipe),
//! and a bar stood at "0s elapsed" while the learner waited for a person.
//! [`Progress`] draws an `indicatif` bar (or a spinner when the length is
//! unknown) that ticks every second on its own when stderr is a terminal;
//! otherwise it writes `what: pos/len message, N s` at most every
//! [`LINE_PERIOD`] from the calls that move it and from [`Progress::tick`]
//! (which a waiting loop calls), and a last line with "(done)".
//!
//! Not real-time: it allocates and writes to stderr.

use std::io::IsTerminal;
use std::time::{Duration, Instant};

/// Shortest time between two plain lines.
pub const LINE_PERIOD: Duration = Duration::from_secs(3);

/// How a [`Progress`] shows itself.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Style {
    /// An `indicatif` bar on stderr (a terminal).
    Bar,
    /// A line every [`LINE_PERIOD`] on stderr.
    Lines,
    /// Nothing (`--json` callers that must keep stderr clean may choose it).
    Hidden,
}

/// A bar or a line printer; see the module doc. Its methods take `&self`
/// (as `indicatif`'s do), so a callback that reports progress can share it.
pub struct Progress {
    bar: Option<indicatif::ProgressBar>,
    style: Style,
    what: String,
    len: Option<u64>,
    start: Instant,
    state: std::sync::Mutex<State>,
}

#[derive(Debug, Default)]
struct State {
    pos: u64,
    message: String,
    last_line: Option<Instant>,
    finished: bool,
    /// Lines written so far.
    written: u64,
}

impl Progress {
    /// Progress of `what` over `len` steps (`None`: unknown), a bar when
    /// stderr is a terminal, lines otherwise.
    pub fn new(what: &str, len: Option<u64>) -> Self {
        let style = if std::io::stderr().is_terminal() {
            Style::Bar
        } else {
            Style::Lines
        };
        Self::with_style(what, len, style)
    }

    /// As [`new`](Self::new), with the style chosen by the caller.
    pub fn with_style(what: &str, len: Option<u64>, style: Style) -> Self {
        let bar = (style == Style::Bar).then(|| {
            let (bar, template) = match len {
                Some(n) => (
                    indicatif::ProgressBar::new(n),
                    "{prefix} [{bar:30}] {pos}/{len} {msg} ({elapsed}, eta {eta})",
                ),
                None => (
                    indicatif::ProgressBar::new_spinner(),
                    "{prefix} {spinner} {msg} ({elapsed})",
                ),
            };
            if let Ok(s) = indicatif::ProgressStyle::with_template(template) {
                bar.set_style(s.progress_chars("=> "));
            }
            bar.set_prefix(what.to_owned());
            // Elapsed time and the spinner move while nothing else does
            // (a learner waiting for a person).
            bar.enable_steady_tick(Duration::from_secs(1));
            bar
        });
        Self {
            bar,
            style,
            what: what.to_owned(),
            len,
            start: Instant::now(),
            state: std::sync::Mutex::new(State::default()),
        }
    }

    /// How it shows itself.
    pub fn style(&self) -> Style {
        self.style
    }

    fn state(&self) -> std::sync::MutexGuard<'_, State> {
        // A panic while holding it leaves plain data: take it anyway.
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Sets the position.
    pub fn set_position(&self, pos: u64) {
        self.state().pos = pos;
        if let Some(b) = &self.bar {
            b.set_position(pos);
        }
        self.tick();
    }

    /// Moves the position by `n`.
    pub fn inc(&self, n: u64) {
        let pos = {
            let mut s = self.state();
            s.pos = s.pos.saturating_add(n);
            s.pos
        };
        if let Some(b) = &self.bar {
            b.set_position(pos);
        }
        self.tick();
    }

    /// Sets the message after the position.
    pub fn set_message(&self, message: impl Into<String>) {
        let message = message.into();
        if let Some(b) = &self.bar {
            b.set_message(message.clone());
        }
        self.state().message = message;
        self.tick();
    }

    /// Writes a line when one is due (the lines style); call it from a
    /// loop that waits.
    pub fn tick(&self) {
        if self.style != Style::Lines {
            return;
        }
        let line = {
            let mut s = self.state();
            let due = !s.finished && s.last_line.is_none_or(|t| t.elapsed() >= LINE_PERIOD);
            if !due {
                return;
            }
            s.last_line = Some(Instant::now());
            s.written += 1;
            self.line_of(&s)
        };
        eprintln!("{line}");
    }

    /// Plain lines written so far (the lines style).
    pub fn lines_written(&self) -> u64 {
        self.state().written
    }

    fn line_of(&self, s: &State) -> String {
        let mut l = format!("{}:", self.what);
        match self.len {
            Some(n) => l.push_str(&format!(" {}/{n}", s.pos)),
            None if s.pos > 0 => l.push_str(&format!(" {}", s.pos)),
            None => {}
        }
        if !s.message.is_empty() {
            l.push_str(&format!(" {}", s.message));
        }
        l.push_str(&format!(", {:.0} s", self.start.elapsed().as_secs_f64()));
        l
    }

    /// Runs `f`, ticking from a scoped thread meanwhile: a blocking call
    /// (a re-execution, a learning run) still gets its lines.
    pub fn while_running<T>(&self, f: impl FnOnce() -> T) -> T {
        let done = std::sync::atomic::AtomicBool::new(false);
        std::thread::scope(|scope| {
            scope.spawn(|| {
                // SYNC: Relaxed: a stop flag, no data published with it.
                while !done.load(std::sync::atomic::Ordering::Relaxed) {
                    self.tick();
                    std::thread::sleep(Duration::from_millis(200));
                }
            });
            let out = f();
            done.store(true, std::sync::atomic::Ordering::Relaxed);
            out
        })
    }

    /// The plain line: `what: pos/len, message, 12 s`.
    pub fn line(&self) -> String {
        self.line_of(&self.state())
    }

    /// Ends it: the bar is cleared, the lines style writes a last line.
    pub fn finish_and_clear(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
        if self.style == Style::Lines && !self.state().finished {
            let line = self.line();
            {
                let mut s = self.state();
                s.finished = true;
                s.written += 1;
            }
            eprintln!("{line} (done)");
        }
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_plain_line_says_what_how_far_and_how_long() {
        let p = Progress::with_style("trials", Some(20), Style::Hidden);
        p.inc(3);
        p.set_message("waiting for a demonstration");
        let l = p.line();
        assert!(
            l.starts_with("trials: 3/20 waiting for a demonstration, "),
            "{l}"
        );
        assert!(l.ends_with(" s"), "{l}");
        let q = Progress::with_style("pick-and-place", None, Style::Hidden);
        q.set_message("moving");
        assert!(
            q.line().starts_with("pick-and-place: moving, "),
            "{}",
            q.line()
        );
        assert_eq!(q.style(), Style::Hidden);
    }

    #[test]
    fn lines_come_from_moves_at_most_every_period_and_from_a_blocking_call() {
        let p = Progress::with_style("test lines", Some(3), Style::Lines);
        p.inc(1);
        p.inc(1);
        // The first move writes; the second is within the period.
        assert_eq!(p.lines_written(), 1);
        // A blocking call longer than the period gets a line of its own
        // (at least one: a stalled host may delay the ticker).
        p.while_running(|| std::thread::sleep(LINE_PERIOD + Duration::from_millis(400)));
        let during = p.lines_written();
        assert!(during >= 2, "{during} lines");
        p.finish_and_clear();
        assert_eq!(p.lines_written(), during + 1);
        // Hidden writes nothing.
        let h = Progress::with_style("hidden", None, Style::Hidden);
        h.inc(5);
        h.finish_and_clear();
        assert_eq!(h.lines_written(), 0);
    }
}
