//! Warnings that can come once a frame (a malformed frame, a filter that had to start over)
//! are let through at most once per interval, with the count of those held back, so that a
//! bad stream cannot flood the log.

/// Lets a repeated event through at most once every interval.
#[derive(Debug, Clone, Copy)]
pub struct RateLimit {
    every_ns: u64,
    last_ns: Option<u64>,
    held: u64,
}

impl RateLimit {
    pub const fn new(every: std::time::Duration) -> Self {
        Self {
            every_ns: every.as_nanos() as u64,
            last_ns: None,
            held: 0,
        }
    }

    /// `Some(held back since the last one let through)` when the event at `now_ns` may be
    /// told, `None` when it is held back (and counted).
    pub fn allow(&mut self, now_ns: u64) -> Option<u64> {
        match self.last_ns {
            Some(last) if now_ns.saturating_sub(last) < self.every_ns => {
                self.held += 1;
                None
            }
            _ => {
                self.last_ns = Some(now_ns);
                Some(std::mem::take(&mut self.held))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_event_a_second_gets_through_with_the_count_held_back() {
        let mut r = RateLimit::new(std::time::Duration::from_secs(1));
        let through: Vec<(u64, u64)> = (0..250u64)
            .filter_map(|i| r.allow(i * 20_000_000).map(|held| (i, held)))
            .collect();
        assert_eq!(
            through,
            vec![(0, 0), (50, 49), (100, 49), (150, 49), (200, 49)]
        );
    }
}
