//! The pitch that the messages' metres lie on: its size and markings (IFAB's field of play
//! of a stadium such as ours), written once for the simulator that draws them, the vision
//! that registers on them and the director that watches play enter a penalty area.
//!
//! Pitch frame: metres, origin at the centre spot, x along the length (the left goal line at
//! x = -52.5), y across it.

/// The pitch's length and width, metres.
pub const LENGTH_M: f64 = 105.0;
pub const WIDTH_M: f64 = 68.0;
pub const CENTRE_CIRCLE_RADIUS_M: f64 = 9.15;
/// A penalty area's depth from its goal line, and half its width.
pub const PENALTY_AREA_DEPTH_M: f64 = 16.5;
pub const PENALTY_AREA_HALF_WIDTH_M: f64 = 20.16;
/// A goal area's depth from its goal line, and half its width.
pub const GOAL_AREA_DEPTH_M: f64 = 5.5;
pub const GOAL_AREA_HALF_WIDTH_M: f64 = 9.16;
/// The penalty spot's distance from its goal line.
pub const PENALTY_SPOT_DISTANCE_M: f64 = 11.0;
pub const CORNER_ARC_RADIUS_M: f64 = 1.0;
/// Half the goal's width (7.32 m between the posts).
pub const GOAL_HALF_WIDTH_M: f64 = 3.66;

/// A goal, and the half of the pitch in front of it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum End {
    /// The goal at x = -52.5.
    Left,
    /// The goal at x = 52.5.
    Right,
}

/// The penalty area a point (`[x, y]`, metres) is in, if any; a point not finite is in none.
/// Its edges are outside (a ball on the line is taken as not in yet).
pub fn penalty_area_of(p: [f64; 2]) -> Option<End> {
    let [x, y] = p;
    if !(x.is_finite() && y.is_finite()) || y.abs() >= PENALTY_AREA_HALF_WIDTH_M {
        return None;
    }
    if x < -LENGTH_M / 2.0 + PENALTY_AREA_DEPTH_M {
        Some(End::Left)
    } else if x > LENGTH_M / 2.0 - PENALTY_AREA_DEPTH_M {
        Some(End::Right)
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_point_is_in_the_penalty_area_it_lies_in_and_never_in_both() {
        assert_eq!(penalty_area_of([-50.0, 0.0]), Some(End::Left));
        assert_eq!(penalty_area_of([-36.1, 20.0]), Some(End::Left));
        assert_eq!(penalty_area_of([50.0, -20.0]), Some(End::Right));
        assert_eq!(penalty_area_of([36.1, 0.0]), Some(End::Right));
        // The edges: 16.5 m out from the goal line, 20.16 m either side of the centre line.
        assert_eq!(penalty_area_of([-36.0, 0.0]), None);
        assert_eq!(penalty_area_of([-35.9, 0.0]), None);
        assert_eq!(penalty_area_of([-50.0, 20.16]), None);
        assert_eq!(penalty_area_of([-50.0, -20.2]), None);
        assert_eq!(penalty_area_of([0.0, 0.0]), None);
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            assert_eq!(penalty_area_of([bad, 0.0]), None);
            assert_eq!(penalty_area_of([-50.0, bad]), None);
        }
    }
}
