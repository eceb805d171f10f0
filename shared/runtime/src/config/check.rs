//! The checks every section's values go through: each names its key.

use super::ConfigError;

/// The one check of a numeric value: finite and within `range` (NaN and infinities are
/// refused by name, never passed on to a `clamp` or a `Duration` that would panic).
pub fn check_range(
    key: &'static str,
    value: f64,
    range: std::ops::RangeInclusive<f64>,
) -> Result<f64, ConfigError> {
    if value.is_finite() && range.contains(&value) {
        Ok(value)
    } else {
        Err(ConfigError::Invalid {
            key,
            value: value.to_string(),
            reason: format!(
                "must be a finite number within {}..={}",
                range.start(),
                range.end()
            ),
        })
    }
}

/// [`check_range`] for a count or a duration in whole units, of any integer type.
pub fn check_count<T: PartialOrd + std::fmt::Display + Copy>(
    key: &'static str,
    value: T,
    range: std::ops::RangeInclusive<T>,
) -> Result<T, ConfigError> {
    if range.contains(&value) {
        Ok(value)
    } else {
        Err(ConfigError::Invalid {
            key,
            value: value.to_string(),
            reason: format!("must be within {}..={}", range.start(), range.end()),
        })
    }
}

/// A value that parses but cannot work, named by its key.
pub(crate) fn invalid(
    key: &'static str,
    value: impl std::fmt::Display,
    reason: &str,
) -> ConfigError {
    ConfigError::Invalid {
        key,
        value: value.to_string(),
        reason: reason.into(),
    }
}
