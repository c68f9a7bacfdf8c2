//! Progress of a long run: a bar on a terminal, periodic plain lines otherwise (rank 0 only).

use std::io::{IsTerminal, Write};
use std::time::Instant;

/// Progress reporter over `total` steps.
pub struct Progress {
    total: u64,
    start: Instant,
    last: Instant,
    every_s: f64,
    tty: bool,
    active: bool,
}

impl Progress {
    /// A reporter; inactive on ranks other than 0.
    pub fn new(total: u64, every_s: f64, rank: i32) -> Self {
        let now = Instant::now();
        Self {
            total: total.max(1),
            start: now,
            last: now,
            every_s,
            tty: std::io::stderr().is_terminal(),
            active: rank == 0,
        }
    }

    /// Report step `step` at simulated time `t_s`, with a free-text status.
    pub fn update(&mut self, step: u64, t_s: f64, status: &str) {
        if !self.active {
            return;
        }
        let now = Instant::now();
        let period = if self.tty { 0.2 } else { self.every_s };
        if now.duration_since(self.last).as_secs_f64() < period && step < self.total {
            return;
        }
        self.last = now;
        let frac = step as f64 / self.total as f64;
        let el = now.duration_since(self.start).as_secs_f64();
        let eta = if frac > 0.0 { el * (1.0 - frac) / frac } else { 0.0 };
        let mut err = std::io::stderr();
        if self.tty {
            let w = 30;
            let n = ((frac * w as f64) as usize).min(w);
            let _ = write!(
                err,
                "\r[{}{}] {:5.1}% step {step}/{} t={t_s:.3e} s eta {eta:.0} s {status}   ",
                "#".repeat(n),
                " ".repeat(w - n),
                100.0 * frac,
                self.total
            );
            if step >= self.total {
                let _ = writeln!(err);
            }
        } else {
            let _ = writeln!(
                err,
                "progress: step {step}/{} ({:.1}%) t={t_s:.3e} s wall {el:.1} s eta {eta:.0} s {status}",
                self.total,
                100.0 * frac
            );
        }
    }
}
