//! Progress of long computations on stderr: a bar when stderr is a terminal, plain lines
//! otherwise, nothing when quiet.

use std::io::IsTerminal;
use std::sync::Mutex;

use indicatif::{ProgressBar, ProgressStyle};

use meshdeploy_engine::{Phase, Progress};

/// Reports [`Progress`] of one job on stderr.
pub struct Reporter {
    inner: Option<Inner>,
}

enum Inner {
    Bar(ProgressBar),
    /// Last tenth reported, per plain-text line.
    Lines(Mutex<i64>),
}

fn phase_name(p: Phase) -> &'static str {
    match p {
        Phase::NetCurve => "net curve",
        Phase::TimeSeries => "time series",
        Phase::ActualMotion => "actual motion",
    }
}

impl Reporter {
    pub fn new(quiet: bool) -> Self {
        let inner = if quiet {
            None
        } else if std::io::stderr().is_terminal() {
            let bar = ProgressBar::new(1000);
            if let Ok(style) =
                ProgressStyle::with_template("{msg:>14} [{bar:40}] {percent:>3}% {elapsed}")
            {
                bar.set_style(style.progress_chars("=> "));
            }
            Some(Inner::Bar(bar))
        } else {
            Some(Inner::Lines(Mutex::new(-1)))
        };
        Self { inner }
    }

    pub fn report(&self, p: Progress) {
        match &self.inner {
            None => {}
            Some(Inner::Bar(bar)) => {
                bar.set_message(phase_name(p.phase));
                bar.set_position((p.fraction * 1000.0).round() as u64);
            }
            Some(Inner::Lines(last)) => {
                let tenth = (p.fraction * 10.0).floor() as i64;
                // A poisoned lock only means another report panicked; keep reporting.
                let mut last = last.lock().unwrap_or_else(|e| e.into_inner());
                if tenth > *last {
                    *last = tenth;
                    eprintln!("progress: {:>3}% {}", tenth * 10, phase_name(p.phase));
                }
            }
        }
    }

    pub fn finish(&self) {
        if let Some(Inner::Bar(bar)) = &self.inner {
            bar.finish_and_clear();
        }
    }
}
