//! The live status of `pitchcam run`: one line per camera while the pipelines run. On a
//! terminal, each line is kept refreshed in place (indicatif) every half second; otherwise a
//! plain line per camera goes to stdout every 5 s. The lines come from `lines`, which asks
//! the supervisors for their figures as a scrape does.

use std::time::Duration;

use crossbeam::channel::{self, Sender};

/// The status lines' thread, until [`StatusLine::stop`].
#[derive(Debug)]
pub struct StatusLine {
    stop: Option<Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl StatusLine {
    /// Shows what `lines` gives, one line each; `None` once there is nothing more to ask.
    pub fn start(lines: impl Fn() -> Option<Vec<String>> + Send + 'static) -> Self {
        let (stop, stopped) = channel::bounded::<()>(1);
        let tty = std::io::IsTerminal::is_terminal(&std::io::stdout());
        let thread = std::thread::spawn(move || {
            let board = tty.then(|| {
                indicatif::MultiProgress::with_draw_target(indicatif::ProgressDrawTarget::stdout())
            });
            let mut bars: Vec<indicatif::ProgressBar> = Vec::new();
            let every = if tty {
                Duration::from_millis(500)
            } else {
                Duration::from_secs(5)
            };
            // Woken by the stop, or when the next lines are due.
            while let Err(channel::RecvTimeoutError::Timeout) = stopped.recv_timeout(every) {
                let Some(lines) = lines() else {
                    break;
                };
                let Some(board) = &board else {
                    let text: String = lines
                        .iter()
                        .map(|l| format!("pitchcam run: {l}\n"))
                        .collect();
                    crate::print_quietly(&text);
                    continue;
                };
                while bars.len() < lines.len() {
                    let bar = board.add(indicatif::ProgressBar::new_spinner());
                    if let Ok(style) = indicatif::ProgressStyle::with_template("{spinner} {msg}") {
                        bar.set_style(style);
                    }
                    bars.push(bar);
                }
                for (bar, line) in bars.iter().zip(lines) {
                    bar.set_message(line);
                    bar.tick();
                }
            }
            for bar in bars {
                bar.finish_and_clear();
            }
            if let Some(board) = board {
                let _ = board.clear();
            }
        });
        Self {
            stop: Some(stop),
            thread: Some(thread),
        }
    }

    pub fn stop(mut self) {
        drop(self.stop.take());
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
