//! The game state the director's choices depend on: where the ball is along the pitch, and
//! play entering a penalty area.

use pitchcam_messages::pitch::{End, LENGTH_M, penalty_area_of};

/// The penalty areas, by the goal they are in front of.
pub const AREAS: [&str; 2] = ["left", "right"];
/// The left area's index in [`AREAS`].
pub const LEFT_AREA: usize = 0;

/// Zones along the pitch, equal in length (10.5 m each).
pub const ZONES: usize = 10;

/// The zone the ball is in, 0 at the left goal line: a ball beyond a goal line counts in the
/// end zone; a ball not seen (`None` or not finite) has no zone.
pub fn zone_of(ball_x_m: Option<f64>) -> Option<usize> {
    let x = ball_x_m.filter(|x| x.is_finite())?;
    let at = ((x + LENGTH_M / 2.0) / LENGTH_M * ZONES as f64).floor();
    Some(at.clamp(0.0, (ZONES - 1) as f64) as usize)
}

/// The penalty area (an index of [`AREAS`]) the ball (`[x, y]`, metres) is in, if any.
pub fn area_of(ball_m: [f64; 2]) -> Option<usize> {
    penalty_area_of(ball_m).map(|end| match end {
        End::Left => LEFT_AREA,
        End::Right => 1,
    })
}

/// Follows the ball from step to step and tells when play enters a penalty area. A ball not
/// seen is taken to be where it was last seen.
#[derive(Debug, Clone, Copy, Default)]
pub struct AreaWatch {
    seen: bool,
    area: Option<usize>,
}

impl AreaWatch {
    /// The area the ball has entered at this step, if it has (it was seen outside it before).
    pub fn step(&mut self, ball_m: Option<[f64; 2]>) -> Option<usize> {
        let ball = ball_m.filter(|b| b.iter().all(|v| v.is_finite()))?;
        let area = area_of(ball);
        let entered = area.filter(|a| self.seen && self.area != Some(*a));
        self.seen = true;
        self.area = area;
        entered
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn play_enters_an_area_once_from_outside_it() {
        assert_eq!(area_of([-50.0, 0.0]), Some(0));
        assert_eq!(area_of([50.0, -20.0]), Some(1));
        assert_eq!(area_of([-50.0, 20.2]), None);
        assert_eq!(area_of([0.0, 0.0]), None);
        assert_eq!(area_of([f64::NAN, 0.0]), None);
        let mut w = AreaWatch::default();
        // First seen inside: not an entry (where it came from is not known).
        assert_eq!(w.step(Some([-50.0, 0.0])), None);
        assert_eq!(w.step(Some([-30.0, 0.0])), None);
        assert_eq!(w.step(None), None);
        assert_eq!(w.step(Some([-40.0, 0.0])), Some(0));
        assert_eq!(w.step(Some([-41.0, 0.0])), None);
        assert_eq!(w.step(None), None);
        assert_eq!(w.step(Some([-41.0, 1.0])), None);
        assert_eq!(w.step(Some([f64::INFINITY, 1.0])), None);
        assert_eq!(w.step(Some([45.0, 1.0])), Some(1));
    }

    #[test]
    fn zones_run_from_the_left_goal_line() {
        assert_eq!(zone_of(Some(-52.5)), Some(0));
        assert_eq!(zone_of(Some(-42.1)), Some(0));
        assert_eq!(zone_of(Some(-41.9)), Some(1));
        assert_eq!(zone_of(Some(0.1)), Some(5));
        assert_eq!(zone_of(Some(52.5)), Some(9));
        assert_eq!(zone_of(Some(80.0)), Some(9));
        assert_eq!(zone_of(Some(-80.0)), Some(0));
        assert_eq!(zone_of(Some(f64::NAN)), None);
        assert_eq!(zone_of(Some(f64::INFINITY)), None);
        assert_eq!(zone_of(None), None);
    }
}
