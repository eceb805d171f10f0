//! The game state the director's choices depend on: where the ball is along the pitch.

/// The pitch's length, metres (x from -52.5 at the left goal line to 52.5).
const LENGTH_M: f64 = 105.0;

/// Zones along the pitch, equal in length (10.5 m each).
pub const ZONES: usize = 10;

/// The zone the ball is in, 0 at the left goal line: a ball beyond a goal line counts in the
/// end zone; a ball not seen (`None` or not finite) has no zone.
pub fn zone_of(ball_x_m: Option<f64>) -> Option<usize> {
    let x = ball_x_m.filter(|x| x.is_finite())?;
    let at = ((x + LENGTH_M / 2.0) / LENGTH_M * ZONES as f64).floor();
    Some(at.clamp(0.0, (ZONES - 1) as f64) as usize)
}

#[cfg(test)]
mod tests {
    use super::*;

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
